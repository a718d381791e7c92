from glob import glob

from setuptools import find_packages, setup

package_name = "cmas_leader"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/gains", glob("gains/*.json")),
        ("share/" + package_name + "/config/synthesis", glob("config/synthesis/*.yaml")),
    ],
    install_requires=["setuptools"],
    # colcon test runs pytest only for a package that names it as a test requirement
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="cmas developers",
    maintainer_email="cmas@example.org",
    description="The leader: references, tracking error, qLPV model, Theorem 1 LMI synthesis, certified gain files, convex and Kanayama laws, and the leader node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "leader = cmas_leader.leader_node:main",
        ],
    },
)
