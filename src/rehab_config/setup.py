"""ament_python build of rehab_config (colcon build, ros2 run).

The module files sit next to this file (flat layout): ``package_dir`` maps the package
onto this directory, and setuptools leaves setup.py itself out of it.
"""
from setuptools import setup

PACKAGE = 'rehab_config'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[PACKAGE],
    package_dir={PACKAGE: '.'},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        # the parameter files, found by rehab_config.schema.CONFIG_DIR in an install
        (f'share/{PACKAGE}/config', ['../../config/rehab.yaml', '../../config/scenarios.yaml',
                                     '../../config/fastdds.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    description=(
        'The parameter schema and the loader of the config/ parameter files (no rclpy)'),
    license='Apache-2.0',
    entry_points={'console_scripts': [
    ]},
)
