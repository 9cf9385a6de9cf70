"""ament_python package nrv_sim: the code is the top-level nrv_sim/ (symlinked here)."""
import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'nrv_sim'


def tree(src, dst):
    """data_files entries for every file under src (relative path), installed under dst."""
    entries = {}
    for root, dirs, files in os.walk(src, followlinks=True):
        dirs[:] = sorted(d for d in dirs if d != '__pycache__' and not d.startswith('.'))
        files = [os.path.join(root, f) for f in files
                 if not f.endswith(('.pyc', '~')) and not f.startswith('.')]
        if files:
            rel = os.path.relpath(root, src)
            target = dst if rel == '.' else os.path.join(dst, rel)
            entries.setdefault(target, []).extend(sorted(files))
    return sorted(entries.items())


share = os.path.join('share', package_name)
data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    (share, ['package.xml']),
]
# Vehicle/aero/chute/criteria data shipped with the package (also package data).
data_files += tree(os.path.join(package_name, 'data'), os.path.join(share, 'data'))
# Launch files for `ros2 launch nrv_sim ...`: either next to package.xml or in the code.
for launch_dir in ('launch', os.path.join(package_name, 'launch')):
    data_files += tree(launch_dir, os.path.join(share, 'launch'))

setup(
    name=package_name,
    version='0.1.0',
    # The top-level package plus all its subpackages (the package dir is a symlink;
    # find_packages follows it), and the bag library nrv_bag (symlink nrv_bag -> ../../../nrv_bag:
    # a top-level package of its own that imports nothing of the NRV; the recorder uses it).
    packages=[package_name] + sorted(
        p for p in find_packages() if p.startswith(package_name + '.')) + ['nrv_bag'],
    package_data={package_name: ['data/*', 'data/**/*']},
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='NRV developers',
    maintainer_email='nrv-dev@example.com',
    description='NRV simulator: physics core and the ROS 2 simulator and recorder nodes',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sim = nrv_sim.ros.sim_node:main',
            'recorder = nrv_sim.ros.recorder_node:main',
            'live = nrv_sim.ros.live_node:main',
        ],
    },
)
