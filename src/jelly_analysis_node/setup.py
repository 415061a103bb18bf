"""ament_python build of jelly_analysis_node for a colcon workspace (the repo's pyproject.toml is
the pip/venv build; both install the same package directory)."""

from setuptools import find_packages, setup

package_name = "jelly_analysis_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    # installed inside the package, where jelly_analysis_node.data finds them
    package_data={"jelly_analysis_node.data": ["trex_demo/*", "calibration_trex_demo.yaml",
                                              "trex_swarm/*",
                                              "calibration_trex_swarm_twin.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="jelly-twin maintainers",
    maintainer_email="maintainers@users.noreply.jellytwin.example",
    description="Swarm statistics, tracking-file readers, figures, analysis, bridge and dashboard nodes",
    license="MIT",
    entry_points={
        "console_scripts": [
            "jelly-analysis-node = jelly_analysis_node.ros.analysis_node:main",
            "jelly-bridge-node = jelly_analysis_node.ros.bridge_node:main",
            "jelly-dashboard = jelly_analysis_node.ros.dashboard_node:main",
            "jelly-bag = jelly_analysis_node.ros.bag_command:main",
        ],
    },
)
