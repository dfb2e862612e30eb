from glob import glob

from setuptools import find_packages, setup

package_name = 'tuna_description'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/meshes', glob('meshes/*.stl')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tuna maintainers',
    maintainer_email='tuna@example.com',
    description='URDF, meshes and state publisher (TF, markers) of the tuna robot fish.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'state_publisher = tuna_description.state_publisher_node:main',
            'urdf = tuna_description.urdf:main',
        ],
    },
)
