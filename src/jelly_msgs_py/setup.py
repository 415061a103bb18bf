"""ament_python build of jelly_msgs_py for a colcon workspace (the repo's pyproject.toml is the
pip/venv build; both install the same package directory)."""

from setuptools import find_packages, setup

package_name = "jelly_msgs_py"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="jelly-twin maintainers",
    maintainer_email="maintainers@users.noreply.jellytwin.example",
    description="Topic names, QoS profiles and numpy <-> ROS 2 message conversions",
    license="MIT",
    entry_points={"console_scripts": []},
)
