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
    entry_points={
        "console_scripts": ["bench = smc_control.nodes.entry:bench", "controller = smc_control.nodes.entry:controller",
                            "live = smc_control.nodes.entry:live", "recorder = smc_control.nodes.entry:recorder",
                            "smc = smc_control.cli:main"],
        # the built-in laws, registered as a plugin registers its own (docs/extending.md)
        "smc.laws": ["smc = smc_control.laws.first_order:FirstOrderSmc",
                     "twisting = smc_control.laws.second_order:Twisting",
                     "super_twisting = smc_control.laws.second_order:SuperTwisting",
                     "quasi_continuous = smc_control.laws.second_order:QuasiContinuous",
                     "adaptive_smc = smc_control.laws.adaptive_smc:AdaptiveSmc",
                     "adaptive_super_twisting = smc_control.laws.adaptive_st:AdaptiveSuperTwisting",
                     "pbsmc = smc_control.laws.pbsmc:PassivityBasedTwisting",
                     "pid = smc_control.laws.baselines:Pid",
                     "backstepping = smc_control.laws.baselines:Backstepping",
                     "constant = smc_control.laws.baselines:Constant"],
    },
)
