"""ament_python package hexo_can_bridge (installed by colcon; `ros2 run hexo_can_bridge <exe>` finds lib/hexo_can_bridge/<exe>)."""
import glob
import os

from setuptools import find_packages, setup

package_name = "hexo_can_bridge"
here = os.path.dirname(os.path.abspath(__file__))
config_dir = os.path.relpath(os.path.join(here, "..", "..", "config"), here)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(f for f in glob.glob(os.path.join(config_dir, "*"))
                                                     if os.path.isfile(f))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="HEXO motion team",
    maintainer_email="hexo@example.org",
    description=open(os.path.join(here, "package.xml")).read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "can_bridge = hexo_can_bridge.bridge_node:main",
            "hexo-can-bench = hexo_can_bridge.bench:main",
            "hexo-can-budget = hexo_can_bridge.budget:main",
        ],
        # python-can finds interfaces by this group: can.Bus(interface="hexo_unix", channel=...)
        "can.interface": ["hexo_unix = hexo_can_bridge.unix_bus:UnixSocketBus"],
    },
)
