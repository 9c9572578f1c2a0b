from setuptools import find_packages, setup

package_name = "umm_scenario"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="umm maintainers",
    maintainer_email="maintainers@umm-robotics.org",
    description="Experiment definitions: plant mismatch, faults, payload, current, sensors, tool path",
    license="Apache-2.0",
)
