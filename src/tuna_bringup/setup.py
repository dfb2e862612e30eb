from glob import glob

from setuptools import find_packages, setup

package_name = 'tuna_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tuna maintainers',
    maintainer_email='tuna@example.com',
    description='Launcher, MCAP recorder, replay and run reports of the tuna graph.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'tuna = tuna_bringup.cli:main',
            'recorder = tuna_bringup.recorder_node:main',
            'replay = tuna_bringup.replay_node:main',
            'view = tuna_bringup.view_node:main',
        ],
    },
)
