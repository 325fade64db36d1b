"""ament_python build of rehab_plant (colcon build, ros2 run).

The module files sit next to this file (flat layout): ``package_dir`` maps the package
onto this directory, and setuptools leaves setup.py itself out of it.
"""
from setuptools import setup

PACKAGE = 'rehab_plant'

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
        'Simulated 2-DOF arm: dynamics, user force, command guard and the plant node'),
    license='Apache-2.0',
    entry_points={'console_scripts': [
    ]},
)
