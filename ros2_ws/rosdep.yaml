# rosdep rules for the keys the project's package.xml files use that rosdistro's rosdep/python.yaml does not define.
# Named by rosdistro's convention for Python packages taken from PyPI: python3-<name>-pip. (Debian and Ubuntu have
# dask and optuna, but far older than the versions requirements.txt pins.) To use them, add this file as a source:
#
#   echo "yaml file://$PWD/ros2_ws/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-smc-actuators.list
#   rosdep update
#   rosdep install --from-paths ros2_ws/src --ignore-src -y
#
# tests/test_packages.py checks that each rule here is used and that every key the packages use is known.
python3-distributed-pip:
  '*':
    pip:
      packages: [distributed]
python3-foxglove-sdk-pip:
  '*':
    pip:
      packages: [foxglove-sdk]
python3-mcap-pip:
  '*':
    pip:
      packages: [mcap]
python3-optuna-pip:
  '*':
    pip:
      packages: [optuna]
