"""Build script for surge_sil: an ament_python package that also installs with plain pip."""

from __future__ import annotations

import runpy
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "surge_sil"
VERSION = "0.1.0"  # keep equal to package.xml <version> and surge_sil.__version__ (checked by a test)

# The node executables' table (surge_sil/nodes/registry.py) is plain data: read without importing the package.
REGISTRY = Path(__file__).resolve().parent / PACKAGE / "nodes" / "registry.py"
NODE_EXECUTABLES = runpy.run_path(str(REGISTRY))["NODE_EXECUTABLES"]

# A real Jazzy install gets rclpy and the message packages from apt (package.xml exec_depends),
# so no ROS wheel is a hard requirement; the `jazzy` extra brings the pip wheels of the same release.
INSTALL_REQUIRES = [
    "numpy",
    "scipy",
    "PyYAML",
    "rosbags>=0.11,<0.12",  # surge_sil.bags.writer closes MCAP chunks through rosbags' MCAP storage object
    "matplotlib",
    "tqdm",
    "threadpoolctl",  # tuning: one BLAS thread for the small batched products of the cost
]

EXTRAS_REQUIRE = {
    "jazzy": [
        "ros-rclpy[fastrtps]==7.1.6",
        "ros-std-msgs~=5.3.0",
        "ros-geometry-msgs~=5.3.0",
        "ros-nav-msgs~=5.3.0",
        "ros-diagnostic-msgs~=5.3.0",
        "ros-std-srvs~=5.3.0",
        "ros-rosgraph-msgs~=2.0.3",
    ],
    "dask": [  # `--scheduler ADDRESS`: run batches on a Dask distributed cluster
        "dask",
        "distributed",
    ],
    "test": [
        "pytest",
        "dask",
        "distributed",
        "pytest-timeout",
        "setuptools",  # test_architecture reads setup.py through setuptools' run_setup
        "mcap",  # the independent MCAP reader of the tests (the project reads MCAP with bags/mcap_scan.py)
        "mcap-ros2-support",
        "control",
        "ruff~=0.17.7",  # CI checks lint and format: a minor release may restyle the formatter
        "colcon-common-extensions",
        "colcon-ros",
        "ros-ament-package==0.16.4",
    ],
}

CONSOLE_SCRIPTS = [
    "surge-sil = surge_sil.cli:main",
    *(f"{entry.name} = {entry.module}:main" for entry in NODE_EXECUTABLES),
]

CONTROLLER_DESIGNS = [
    "pid = surge_sil.core.controllers.pid:design_pid",
    "mrc = surge_sil.core.controllers.mrc:design_mrc",
    "imc = surge_sil.core.controllers.imc:design_imc",
]

setup(
    name=PACKAGE,
    version=VERSION,
    description="ROS 2 Jazzy software-in-the-loop bench for surge-speed control of a T200-driven vehicle.",
    license="MIT",
    python_requires=">=3.10",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.xml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.py"))),
    ],
    install_requires=INSTALL_REQUIRES,
    extras_require=EXTRAS_REQUIRE,
    zip_safe=False,
    entry_points={
        "console_scripts": CONSOLE_SCRIPTS,
        "surge_sil.controllers": CONTROLLER_DESIGNS,
    },
)
