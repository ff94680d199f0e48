"""Packaging of exo_control (ament_python): colcon on a full ROS 2 install, pip in the venv."""

from setuptools import find_packages, setup

PACKAGE = "exo_control"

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
    description="PSMC and PID joint controllers for the PMA exoskeleton and the controller node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller = exo_control.controller_node:main",
        ],
    },
)
