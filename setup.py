"""Install the quadgrasp_ros ament_python package (core algorithms, adapters, node and CLI)."""

import glob

from setuptools import find_packages
from setuptools import setup

PACKAGE_NAME = 'quadgrasp_ros'
SHARE = 'share/' + PACKAGE_NAME

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(include=['quadgrasp_core', 'quadgrasp_core.*', 'msg_adapters',
                                    'quadgrasp_ros']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        (SHARE, ['package.xml']),
        (SHARE + '/config', sorted(glob.glob('config/*.yaml'))),
        (SHARE + '/config/grippers', sorted(glob.glob('config/grippers/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='quadgrasp maintainers',
    maintainer_email='quadgrasp@example.com',
    description='Parallel-gripper grasp planning on quadric surface decompositions of meshes.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'grasp_planner = quadgrasp_ros.grasp_planner:main',
            'quadgrasp = quadgrasp_ros.cli:main',
        ],
    },
)
