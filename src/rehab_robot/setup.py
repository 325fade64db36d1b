"""ament_python build of rehab_robot (colcon build, ros2 run).

The module files sit next to this file (flat layout): ``package_dir`` maps the package
onto this directory, and setuptools leaves setup.py itself out of it.
"""
from setuptools import setup

PACKAGE = 'rehab_robot'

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
        'The robot side: one loop, every duty of the driver contract, over a hardware backend'),
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'plant = rehab_robot.node:main',
    ]},
)
