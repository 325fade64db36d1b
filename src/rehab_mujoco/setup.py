"""ament_python build of rehab_mujoco (colcon build, ros2 run).

The module files sit next to this file (flat layout): ``package_dir`` maps the package
onto this directory, and setuptools leaves setup.py itself out of it.  The URDF is
generated here, from ../../config/rehab.yaml, into urdf/ (not in git: the config is its
one source) and installed to share/rehab_mujoco/urdf/.
"""
import sys
from pathlib import Path

from setuptools import setup

PACKAGE = 'rehab_mujoco'
HERE = Path(__file__).resolve().parent


def generate_urdf() -> str:
    """Write urdf/rehab_arm.urdf of the default config; its path relative to here."""
    sys.path.insert(0, str(HERE.parent))        # src/: rehab_config from the source tree
    from rehab_config.schema import load_config
    from rehab_mujoco.robot_description import URDF_FILE_NAME, write_urdf
    cfg = load_config()
    write_urdf(HERE / 'urdf' / URDF_FILE_NAME, cfg.robot, cfg.safety)
    return f'urdf/{URDF_FILE_NAME}'


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[PACKAGE],
    package_dir={PACKAGE: '.'},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/urdf', [generate_urdf()]),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    description=("The arm's URDF (generated from config/rehab.yaml), a MuJoCo plant and "
                 'its driver node'),
    license='Apache-2.0',
    entry_points={'console_scripts': [
    ]},
)
