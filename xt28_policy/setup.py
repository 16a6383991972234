from setuptools import find_packages, setup

PACKAGE = "xt28_policy"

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
    description="PPO controller of the Xt28: model, training, curriculum, export, evaluation and the policy node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "xt28-demo = xt28_policy.demo:main",
            "xt28-bringup = xt28_policy.bringup:main",
            "xt28-train = xt28_policy.train:main",
            "xt28-evaluate = xt28_policy.evaluate:main",
            "policy_node = xt28_policy.policy_node:main",
            "xt28-experiments = xt28_policy.experiments.cli:main",
            "xt28-report = xt28_policy.recording_report:main",
        ],
    },
)
