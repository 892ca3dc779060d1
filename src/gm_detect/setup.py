from setuptools import find_packages, setup

PACKAGE = "gm_detect"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    include_package_data=True,
    package_data={PACKAGE: ["**/*.pt", "**/*.json", "**/*.yaml", "**/*.md"]},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="gm maintainers",
    maintainer_email="maintainers@gm-project.org",
    description="Sensor input (bags, images, video) and detector nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "gm-bag = gm_detect.bag_cli:main",
            "gm-pose-detector = gm_detect.pose_detector_node:main",
            "gm-simulated-detector = gm_detect.simulated_detector_node:main",
            "gm-video2bag = gm_detect.video2bag:main",
        ],
    },
)
