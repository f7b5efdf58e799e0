"""ament_python package hipbi_ros (also installable with plain ``pip install .``)."""

import os
from glob import glob

from setuptools import find_packages, setup

package_name = "hipbi_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["hipbi_ros", "hipbi_ros.*", "sim_bridge", "sim_bridge.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        (os.path.join("share", package_name, "config"), glob("config/*.yaml")),
        (os.path.join("share", package_name, "launch"), glob("launch/*.launch.py")),
    ],
    package_data={"hipbi_ros": []},
    install_requires=["setuptools", "numpy", "numba>=0.60", "scipy", "pyyaml", "matplotlib",
                      "tqdm"],
    zip_safe=True,
    maintainer="hipbi_ros maintainers",
    maintainer_email="hipbi-ros@example.com",
    description="HiPBI: hierarchical policy blending as inference for reactive robot control",
    license="BSD-3-Clause",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "hipbi-bench = hipbi_ros.bench.cli:main",
            "hipbi-perf = hipbi_ros.bench.perf:main",
            "controller = hipbi_ros.nodes.controller:main",
            "planner = hipbi_ros.nodes.planner:main",
            "sim_bridge = sim_bridge.bridge_node:main",
            "recorder = hipbi_ros.nodes.recorder:main",
            "hipbi-demo = hipbi_ros.demo:main",
            "hipbi-bag = hipbi_ros.bag:main",
        ],
    },
)
