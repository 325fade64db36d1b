"""ament_python build of rehab_canopen (colcon build, ros2 run).

The module files sit next to this file (flat layout): ``package_dir`` maps the package
onto this directory, and setuptools leaves setup.py itself out of it.
"""
from setuptools import setup

PACKAGE = 'rehab_canopen'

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
    description='CiA 402 drives over CANopen: a backend of the robot side, and emulated drives',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'emulator = rehab_canopen.emulator:main',
    ]},
)
