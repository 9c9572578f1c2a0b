from setuptools import find_packages, setup

package_name = "umm_sim"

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
    description="Simulator of DC drives plus an arm in water, with faults; stands in for real drives",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = umm_sim.sim_node:main",
        ],
    },
)
