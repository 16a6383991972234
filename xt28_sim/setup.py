from setuptools import find_packages, setup

PACKAGE = "xt28_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={PACKAGE: ["data/**/*", "substeps.c"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="XT28 maintainers",
    maintainer_email="maintainers@xt28.dev",
    description="PyBullet simulation of the Xt28 forwarder: vehicle, terrains, sensors, reward, Gymnasium env and the simulator node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "xt28-render = xt28_sim.render:main",
            "xt28-dem = xt28_sim.scan.cli:main",
            "sim_node = xt28_sim.sim_node:main",
        ],
    },
)
