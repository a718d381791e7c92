from setuptools import find_packages, setup

package_name = "cmas_sim"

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
    description="The kinematic simulator node (lockstep unicycles, /clock), its rates and the viz node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim = cmas_sim.sim_node:main",
            "viz = cmas_sim.viz_node:main",
        ],
    },
)
