from glob import glob

from setuptools import find_packages, setup

PACKAGE = "needle_planner"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["needle_planner*", "needle_driver*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        (
            "share/" + PACKAGE + "/config",
            glob("config/*.yaml") + glob("config/*.xml") + glob("config/*.dbc")
            + glob("config/*.csv") + glob("config/*.rviz"),
        ),
        ("share/" + PACKAGE + "/config/scenarios", glob("config/scenarios/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.xml")),
        ("share/" + PACKAGE + "/config/sros2", glob("config/sros2/*.xml")),
        ("share/" + PACKAGE + "/config/foxglove",
         glob("config/foxglove/*.json") + glob("config/foxglove/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Ribbon planner developers",
    maintainer_email="ribbon-planner@example.org",
    description="Planning and drive software for a tendon-driven ribbon needle",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "planner = needle_planner.ros.planner_node:main",
            "foxglove_bridge = needle_planner.ros.foxglove_bridge:main",
            "needle-plan = needle_planner.tools.plan:main",
            "needle-console = needle_planner.tools.console:main",
            "needle-demo = needle_planner.tools.demo:main",
            "needle-calibrate = needle_planner.tools.calibrate:main",
            "needle-record = needle_planner.tools.record:main",
            "needle-replay = needle_planner.tools.replay:main",
            "needle-report = needle_planner.tools.report:main",
            "needle-tissue-sim = needle_planner.tools.tissue_sim:main",
            "driver = needle_driver.ros.driver_node:main",
            "needle-actuator-sim = needle_driver.simulator_cli:main",
        ],
    },
)
