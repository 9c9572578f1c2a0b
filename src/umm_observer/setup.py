from setuptools import find_packages, setup

package_name = "umm_observer"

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
    description="Per-joint diagnostic sliding-mode observers of the unmodelled drive torque",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "observer_node = umm_observer.observer_node:main",
            "replay = umm_observer.replay:main",
        ],
    },
)
