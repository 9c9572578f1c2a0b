from setuptools import find_packages, setup

package_name = "umm_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="umm maintainers",
    maintainer_email="maintainers@umm-robotics.org",
    description="Launcher, MCAP recorder and the paper experiment report",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder_node = umm_bringup.recorder_node:main",
            "launch_experiment = umm_bringup.launcher:main",
            "reindex_bag = umm_bringup.reindex:main",
            "composed_nodes = umm_bringup.composition:main",
        ],
    },
)
