"""ament_python package compass_dmoc_ros: ``colcon build``, then
``ros2 run compass_dmoc_ros gait_publisher``.

The node imports the ``compass_dmoc`` library, which is installed with pip (it is not a
ROS package); the same node also runs from the pip install as ``compass-dmoc-node``.
"""

from glob import glob

from setuptools import setup

PACKAGE = "compass_dmoc_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        # urdf/ links to the repository's urdf/: compass_gait_walking.urdf is the robot
        # whose joints the JointStates name (robot_state_publisher, RViz).
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="compass_dmoc developers",
    maintainer_email="compass-dmoc@users.noreply.github.com",
    description="ROS 2 node streaming compass_dmoc gaits as JointState / JointTrajectory.",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "gait_publisher = compass_dmoc_ros.gait_publisher:main",
        ],
    },
)
