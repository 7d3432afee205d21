from glob import glob

from setuptools import find_packages, setup

package_name = 'stewart_vision'

# One executable per node, plus the all-in-one pipeline and the tools. `ros2 run stewart_vision
# <name>` runs install/stewart_vision/lib/stewart_vision/<name>.
EXECUTABLES = {
    'pipeline': 'stewart_vision.pipeline:main',
    'sim': 'stewart_vision.nodes.sim_node:main',
    'camera': 'stewart_vision.nodes.camera_node:main',
    'marker_detector': 'stewart_vision.nodes.detector_node:main',
    'pose_estimator': 'stewart_vision.nodes.estimator_node:main',
    'inverse_kinematics': 'stewart_vision.nodes.ik_node:main',
    'leg_controller': 'stewart_vision.nodes.controller_node:main',
    'monitor': 'stewart_vision.nodes.monitor_node:main',
    'calibrate_intrinsics': 'stewart_vision.tools.calibrate_intrinsics:main',
    'calibrate_extrinsics': 'stewart_vision.tools.calibrate_extrinsics:main',
    'calibrate_paper': 'stewart_vision.tools.calibrate_paper:main',
    'print_markers': 'stewart_vision.tools.print_markers:main',
}

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='stewart_vision maintainers',
    maintainer_email='maintainers@stewart-vision.dev',
    description='Camera-based feedback for a 6-DOF Stewart platform',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
