import os
from glob import glob

from setuptools import find_packages, setup

package_name = "umm_common"
# The repository's config/ (arms, drives, scenarios, node parameter files) is installed into
# share/umm_common/config, where umm_common.config.resolve_path finds it from any directory.
CONFIG = os.path.join("..", "..", "config")
config_files = {}
for path in sorted(glob(os.path.join(CONFIG, "**", "*"), recursive=True)):
    if os.path.isfile(path):
        rel = os.path.relpath(os.path.dirname(path), CONFIG)
        dest = os.path.normpath(os.path.join("share", package_name, "config", rel))
        config_files.setdefault(dest, []).append(path)

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ] + sorted(config_files.items()),
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="umm maintainers",
    maintainer_email="maintainers@umm-robotics.org",
    description="What every umm node shares, and the shipped config files",
    license="Apache-2.0",
)
