from setuptools import find_packages, setup

PACKAGE = "xt28_msgs_py"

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
    description="The conventions both sides of the Xt28 stack agree on: topics, QoS, frames, joint order, the observation layout, the piston conversion and numpy <-> ROS message conversions.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder_node = xt28_msgs_py.recorder_node:main",
            "xt28-mcap-recover = xt28_msgs_py.recovery:main",
        ],
    },
)
