from glob import glob

from setuptools import find_packages, setup

package_name = "cmas_tools"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/scenarios", glob("scenarios/*.yaml")),
        ("share/" + package_name + "/config", glob("config/*.yaml")),  # hosts-example.yaml (docs/multihost.md)
    ],
    install_requires=["setuptools"],
    # colcon test runs pytest only for a package that names it as a test requirement
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="cmas developers",
    maintainer_email="cmas@example.org",
    description="The cmas command and every subcommand, the scenario format, the launcher, MCAP bags (recorder, writer, reader) and the analysis of runs.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cmas = cmas_tools.cli:main",
            "recorder = cmas_tools.bag.recorder_node:main",
            "team = cmas_tools.launch.team_process:main",
        ],
    },
)
