"""ament_python build of rehab_bringup (colcon build, ros2 run).

The module files sit next to this file (flat layout): ``package_dir`` maps the package
onto this directory, and setuptools leaves setup.py itself out of it.
"""
from setuptools import setup

PACKAGE = 'rehab_bringup'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[PACKAGE],
    package_dir={PACKAGE: '.'},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    description=(
        'Node table, run CLI, supervisor and the composed (one-process) graph'),
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'bringup = rehab_bringup.bringup:main',
        'composed = rehab_bringup.composed:main',
    ]},
)
