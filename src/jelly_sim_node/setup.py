"""ament_python build of jelly_sim_node for a colcon workspace (the repo's pyproject.toml is the
pip/venv build; both install the same package directory). In a workspace:

    ros2 run jelly_sim_node jelly-sim-node --ros-args --params-file config/jelly_sim_node.yaml
"""

from setuptools import find_packages, setup

package_name = "jelly_sim_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    # installed inside the package, where jelly_sim_node.data finds it
    package_data={"jelly_sim_node.data": ["fit_trex_sunbleak.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="jelly-twin maintainers",
    maintainer_email="maintainers@users.noreply.jellytwin.example",
    description="ABP-jellyfish swarm model, simulation node, jelly-sim command line and twin demo",
    license="MIT",
    entry_points={
        "console_scripts": [
            "jelly-sim = jelly_sim_node.apps.cli:main",
            "jelly-sim-node = jelly_sim_node.ros.sim_node:main",
            "jelly-fit-node = jelly_sim_node.ros.fit_node:main",
            "jelly-forecast-node = jelly_sim_node.ros.forecast_node:main",
            "jelly-twin-demo = jelly_sim_node.apps.twin_demo:main",
        ],
    },
)
