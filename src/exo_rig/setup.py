"""Packaging of exo_rig (ament_python): colcon on a full ROS 2 install, pip in the venv."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "exo_rig"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        # The rig configurations live at the top of the workspace (config/).
        ("share/" + PACKAGE + "/config", sorted(glob("../../config/*.yaml") + glob("../../config/*.xml"))),
        ("share/" + PACKAGE + "/config/variants", sorted(glob("../../config/variants/*.yaml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Exoskeleton rig software team",
    maintainer_email="rig-software@example.org",
    description="The PMA exoskeleton rig contract: configuration, topics, QoS, message codec, "
                "command gate, node plumbing and parameters, and the hardware bridge template.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["bridge_template = exo_rig.bridge_template:main"]},
)
