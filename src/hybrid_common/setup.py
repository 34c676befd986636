"""Setup for the hybrid_common ament_python package (pip- and colcon-installable)."""
from setuptools import find_packages, setup

package_name = "hybrid_common"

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
    description="Shared core of the hybrid structural control suite: model, plant, actuators, design files, contract.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
