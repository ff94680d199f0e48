"""Packaging of exo_sim (ament_python): colcon on a full ROS 2 install, pip in the venv."""
from setuptools import find_packages, setup

PACKAGE = "exo_sim"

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
    description="Simulated PMA exoskeleton rig: model core and the plant node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "plant = exo_sim.plant_node:main",
        ],
    },
)
