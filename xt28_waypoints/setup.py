from setuptools import find_packages, setup

PACKAGE = "xt28_waypoints"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={PACKAGE: ["data/**/*"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="XT28 maintainers",
    maintainer_email="maintainers@xt28.dev",
    description="Routes for the Xt28 and the waypoint node that sequences their targets.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "waypoint_node = xt28_waypoints.waypoint_node:main",
        ],
    },
)
