from setuptools import find_packages, setup

package_name = "umm_dynamics"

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
    description="Hydrodynamic inverse dynamics (recursive Newton-Euler with added mass, buoyancy, strip-theory drag) "
                "and the DC drive model of an underwater manipulator",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "idp_node = umm_dynamics.idp_node:main",
        ],
    },
)
