"""ament_python packaging of smc_control (colcon and pip both build it)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "smc_control"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        # the launch files and the names they read (names.json: they import nothing of the project)
        ("share/" + PACKAGE + "/launch", [*sorted(glob("launch/*.launch.py")), "launch/names.json"]),
    ],
    install_requires=["numpy", "scipy", "numba", "rosbags", "smc_msgs_py", "smc_plant_sim"],
    zip_safe=True,
    description="Sliding-mode control laws, Levant differentiator, offline simulator, controller and recorder nodes, and the smc command.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["bench = smc_control.nodes.bench_node:main", "controller = smc_control.nodes.controller_node:main", "live = smc_control.nodes.live_node:main", "recorder = smc_control.nodes.recorder_node:main", "smc = smc_control.cli:main"]},
)
