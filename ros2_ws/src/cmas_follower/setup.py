from setuptools import find_packages, setup

package_name = "cmas_follower"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    # colcon test runs pytest only for a package that names it as a test requirement
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="cmas developers",
    maintainer_email="cmas@example.org",
    description="Followers: graph utilities, the leader-follower consensus protocol of Section 5, and the follower node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "follower = cmas_follower.follower_node:main",
        ],
    },
)
