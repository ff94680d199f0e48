"""Packaging of exo_tools (ament_python): colcon on a full ROS 2 install, pip in the venv."""

from setuptools import find_packages, setup

PACKAGE = "exo_tools"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["data/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Exoskeleton rig software team",
    maintainer_email="rig-software@example.org",
    description=("Reference trajectories, MCAP recorder, offline simulation, bag replay and identification "
                 "for the PMA exoskeleton rig."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "reference = exo_tools.reference_node:main",
            "recorder = exo_tools.recorder_node:main",
            "exo = exo_tools.cli:main",
        ],
    },
)
