"""ament_python packaging of smc_msgs_py (colcon and pip both build it)."""

from setuptools import find_packages, setup

PACKAGE = "smc_msgs_py"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["numpy"],
    zip_safe=True,
    description="Shared vocabulary of the smc project: topics, QoS, message layouts, parameter schema and conversions.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
