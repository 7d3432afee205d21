from glob import glob

from setuptools import find_packages, setup

package_name = 'stewart_vision'

# One executable per node, plus the all-in-one pipeline and the tools. `ros2 run stewart_vision
# <name>` runs install/stewart_vision/lib/stewart_vision/<name>.
EXECUTABLES = {
    'pipeline': 'stewart_vision.ros.pipeline:main',
    'sim': 'stewart_vision.ros.sim:main',
    'camera': 'stewart_vision.ros.camera:main',
    'marker_detector': 'stewart_vision.ros.marker_detector:main',
    'pose_estimator': 'stewart_vision.ros.pose_estimator:main',
    'inverse_kinematics': 'stewart_vision.ros.inverse_kinematics:main',
    'leg_controller': 'stewart_vision.ros.leg_controller:main',
    'monitor': 'stewart_vision.ros.monitor:main',
    'viewer': 'stewart_vision.ros.viewer:main',
    'record': 'stewart_vision.ros.record:main',
    'calibrate_intrinsics': 'stewart_vision.tools.calibrate_intrinsics:main',
    'calibrate_extrinsics': 'stewart_vision.tools.calibrate_extrinsics:main',
    'calibrate_paper': 'stewart_vision.tools.calibrate_paper:main',
    'print_markers': 'stewart_vision.tools.print_markers:main',
    'report': 'stewart_vision.tools.report:main',
    'compile_kernels': 'stewart_vision.tools.compile_kernels:main',
}

setup(
    name=package_name,
    version='0.1.0',
    # benchmarks/ is a package of the checkout (python -m benchmarks.<name>), not of the wheel.
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks', 'benchmarks.*']),
    # The core finds its platform description as package data; ROS users find it (and the
    # params, transport and layout files) in share/stewart_vision/config.
    package_data={package_name: ['data/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
         sorted(glob('config/*.yaml') + glob('config/*.xml') + glob('config/*.json')) +
         ['stewart_vision/data/platform.yaml']),
    ],
    # Runtime dependencies for pip (versions are pinned in requirements.txt). rclpy and the
    # message packages come from the ROS distribution (apt, or the ros-jazzy-* wheels).
    install_requires=['setuptools', 'numpy', 'scipy', 'opencv-python-headless', 'numba',
                      'mujoco', 'PyYAML', 'rosbags', 'mcap', 'foxglove-sdk', 'matplotlib'],
    zip_safe=True,
    maintainer='stewart_vision maintainers',
    maintainer_email='maintainers@stewart-vision.dev',
    description='Camera-based feedback for a 6-DOF Stewart platform',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
