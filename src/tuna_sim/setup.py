from setuptools import find_packages, setup

package_name = 'tuna_sim'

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
        'Kane-method dynamics simulator of the electromagnetically driven tuna robot fish.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sim = tuna_sim.sim_node:main',
            'emulator = tuna_sim.emulator:main',
        ],
    },
)
