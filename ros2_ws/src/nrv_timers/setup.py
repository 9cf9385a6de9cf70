"""ament_python package nrv_timers: the code is the top-level nrv_timers/ (symlinked here)."""
from setuptools import find_packages, setup

package_name = 'nrv_timers'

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
    description='NRV onboard timer logic and the ROS 2 timer node',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'timers = nrv_timers.ros.timer_node:main',
        ],
    },
)
