"""Setup for the hybrid_testbed ament_python package (pip- and colcon-installable)."""
from setuptools import find_packages, setup

package_name = "hybrid_testbed"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["data/*", "data/**/*"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Hybrid structural control maintainers",
    maintainer_email="maintainers@hybrid-structural-control.invalid",
    description="Bringup for the hybrid structural control suite: launcher, configs, evaluation, recording.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "hybrid-testbed = hybrid_testbed.launcher:main",
        "hybrid-evaluate = hybrid_testbed.evaluate_cli:main",
        "hybrid-record = hybrid_testbed.recorder_node:main",
        "hybrid-control-host = hybrid_testbed.control_host:main",
        "hybrid-identify = hybrid_testbed.identify_cli:main",
        "hybrid-live = hybrid_testbed.live_node:main",
    ]},
)
