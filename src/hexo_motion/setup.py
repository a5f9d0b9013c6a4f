"""ament_python package hexo_motion (installed by colcon; `ros2 run hexo_motion <exe>` finds lib/hexo_motion/<exe>)."""
import glob
import os

from setuptools import find_packages, setup

package_name = "hexo_motion"
here = os.path.dirname(os.path.abspath(__file__))
config_dir = os.path.relpath(os.path.join(here, "..", "..", "config"), here)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # files only: config/ also has folders (foxglove/, fastdds/), installed below each as its own
        ("share/" + package_name + "/config", sorted(p for p in glob.glob(os.path.join(config_dir, "*")) if os.path.isfile(p))),
        ("share/" + package_name + "/config/foxglove", sorted(glob.glob(os.path.join(config_dir, "foxglove", "*.json")))),
        ("share/" + package_name + "/config/fastdds", sorted(glob.glob(os.path.join(config_dir, "fastdds", "*.xml")))),
        ("share/" + package_name + "/launch", sorted(glob.glob("launch/*.launch.py"))),
    ],
    # The operator page's files (HTML/JS/CSS, vendored uPlot) are served from the installed package.
    package_data={"hexo_motion.operator_view": ["static/*.html", "static/*.js", "static/*.css",
                                                "static/vendor/*"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="HEXO motion team",
    maintainer_email="hexo@example.org",
    description=open(os.path.join(here, "package.xml")).read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
        "hexo-bench = hexo_motion.bench.cli:main",
        "hexo-gait-validate = hexo_motion.bench.gait_detection:main",
        "gait_phase = hexo_motion.nodes.gait_phase_node:main",
        "promp_generator = hexo_motion.nodes.promp_generator_node:main",
        "pibb_adapter = hexo_motion.nodes.pibb_adapter_node:main",
        "hexo-demo = hexo_motion.demo.run:main",
        "recorder = hexo_motion.nodes.recorder_node:main",
        "bag_player = hexo_motion.nodes.player_node:main",
        "hexo-bag-bench = hexo_motion.bag.bench:main",
        "hexo-bag = hexo_motion.offline.cli:bag_main",
        "hexo-learn = hexo_motion.offline.cli:learn_main",
        "hexo-eval = hexo_motion.offline.cli:eval_main",
        "operator_view = hexo_motion.nodes.operator_view_node:main",
        "hexo-view = hexo_motion.operator_view.bag_view:main",
        "foxglove_bridge = hexo_motion.nodes.foxglove_bridge_node:main",
        "base_heartbeat = hexo_motion.nodes.base_heartbeat_node:main",
        "hexo_graph = hexo_motion.nodes.graph_host:main",
        ],
    },
)
