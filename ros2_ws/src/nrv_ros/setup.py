"""ament_python package nrv_ros: the code is the top-level nrv_ros/ (symlinked here)."""
from setuptools import find_packages, setup

package_name = 'nrv_ros'

setup(
    name=package_name,
    version='0.1.0',
    # The top-level package plus all its subpackages (the package dir is a symlink;
    # find_packages follows it).
    packages=[package_name] + sorted(
        p for p in find_packages() if p.startswith(package_name + '.')),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='NRV developers',
    maintainer_email='nrv-dev@example.com',
    description='NRV ROS layer shared by every node: the ROS 2 contract, process start-up, heartbeats',
    license='Apache-2.0',
    tests_require=['pytest'],
    # no executables: a library for the nodes of nrv_timers, nrv_sim and nrv_design
)
