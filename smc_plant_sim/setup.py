"""ament_python packaging of smc_plant_sim (colcon and pip both build it)."""

from setuptools import find_packages, setup

PACKAGE = "smc_plant_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["numpy", "numba", "smc_msgs_py"],
    zip_safe=True,
    description="Simulated mechatronic actuators (EGR valve, series elastic actuator, spherical motor), reference trajectories, and their ROS 2 nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["plant = smc_plant_sim.nodes.entry:plant",
                            "reference = smc_plant_sim.nodes.entry:reference"],
        # the built-in plants and trajectories, registered as a plugin registers its own (docs/extending.md)
        "smc.plants": ["egr = smc_plant_sim.plants.egr:EgrPlant", "sea = smc_plant_sim.plants.sea:SeaPlant",
                       "spherical = smc_plant_sim.plants.spherical:SphericalPlant"],
        "smc.trajectories": ["egr_benchmark = smc_plant_sim.trajectories:EgrBenchmark",
                             "sea_case1 = smc_plant_sim.trajectories:SeaCase1",
                             "sea_case2 = smc_plant_sim.trajectories:SeaCase2",
                             "step = smc_plant_sim.trajectories:StepTrajectory",
                             "staircase = smc_plant_sim.trajectories:Staircase",
                             "ramp = smc_plant_sim.trajectories:RampTrajectory",
                             "sine = smc_plant_sim.trajectories:SineTrajectory"],
    },
)
