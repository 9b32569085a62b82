"""ament_python package setup for intarder_ros.

Works two ways: `colcon build` on a ROS 2 Jazzy install (setup.cfg puts the
console scripts in lib/intarder_ros so `ros2 run intarder_ros <node>` finds
them) and `pip install .` into a plain venv (the scripts land in bin/).
"""
from glob import glob

from setuptools import find_packages, setup

package_name = "intarder_ros"

NODES = [
    "retarder_plant",
    "cooling_system",
    "vehicle_dynamics",
    "bremsomatic_controller",
    "can_gateway",
    "test_harness",
    "bag_recorder",
    "live_view",
    "fmu_node",
]

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    # the FMU's loader, compiled into every FMU `intarder fmu build` writes
    package_data={package_name + ".fmi": ["loader.c"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.dbc")),
        ("share/" + package_name + "/config/scenarios", glob("config/scenarios/*.yaml")),
        ("share/" + package_name + "/config/sweeps", glob("config/sweeps/*.yaml")),
        ("share/" + package_name + "/config/compare", glob("config/compare/*.yaml")),
        ("share/" + package_name + "/config/foxglove", glob("config/foxglove/*.json")),
        ("share/" + package_name + "/config/fmu", glob("config/fmu/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ] + [  # the shipped reference runs (doc/compare.md), a folder each
        ("share/" + package_name + "/" + folder.rstrip("/"), glob(folder + "*"))
        for folder in sorted(glob("config/references/*/"))
    ],
    install_requires=[
        "setuptools",
        "numpy",
        "scipy",
        "matplotlib",
        "pyyaml",
        "numba",
        "python-can>=4.4",
        "cantools>=39",
        "rosbags>=0.11",
        "can-j1939>=2.0",
        # CAN across processes (intarder can serve, --can remote:ws://...): a bus served over WebSocket
        "python-can-remote>=0.3",
        # intarder sweep: results table, Dask cluster, sensitivity designs, plots, progress
        "pyarrow>=14",
        "distributed>=2024.1",
        "SALib>=1.4.8",
        "tqdm>=4.60",
        "pandas",
        # live_view: the Foxglove WebSocket server (speaks the foxglove.sdk.v1 subprotocol)
        "foxglove-sdk>=0.30,<1",
        # a Foxglove WebSocket client for the live view's cost benchmark (and the tests' own client)
        "websockets>=12",
    ],
    extras_require={
        # pip-only installs take ROS 2 Jazzy's Python packages from PyPI;
        # on a real ROS install rclpy and the messages come from the system.
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces"],
        # mcap-ros2-support: the tests read the bags' CAN frames (/can/tx, /can/rx) through mcap's ROS 2 decoder
        "test": ["pytest", "pytest-xdist>=3.2", "colcon-core", "colcon-ros", "mcap-ros2-support>=0.5"],
        # FMI both ways (doc/fmi.md): `intarder fmu build` packs the models with pythonfmu; the fmu_node
        # and `intarder graph --fmu` step FMUs through fmpy
        "fmi": ["pythonfmu>=0.7,<0.8", "fmpy>=0.3.20"],
    },
    zip_safe=True,
    maintainer="intarder_ros maintainers",
    maintainer_email="maintainers@intarder-ros.invalid",
    description="ZF-Intarder retarder truck-bus emulation for HIL/SIL on ROS 2",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            f"{name} = {package_name}.nodes.{name}:main" for name in NODES
        ]
        # several of the nodes composed in one process, on one executor
        + [f"intarder_container = {package_name}.runtime.container:main"]
        + [f"intarder = {package_name}.cli:main"],
    },
)
