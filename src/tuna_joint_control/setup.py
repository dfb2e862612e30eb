from setuptools import find_packages, setup

package_name = 'tuna_joint_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tuna maintainers',
    maintainer_email='tuna@example.com',
    description=(
        'Per-joint FFT + PID swing controllers and the H-bridge serial bridge of the tuna '
        'robot fish.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'joint_controller = tuna_joint_control.controller_node:main',
            'hbridge_bridge = tuna_joint_control.hbridge_node:main',
        ],
    },
)
