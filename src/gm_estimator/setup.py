from setuptools import find_packages, setup

PACKAGE = "gm_estimator"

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
    description="Body model, egocentrization, motion cVAE and the estimator node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "gm-data = gm_estimator.data.corpus:main",
            "gm-train-cvae = gm_estimator.cvae.train:main",
            "gm-eval-cvae = gm_estimator.cvae.evaluate:main",
            "gm-estimator = gm_estimator.estimator.node:main",
            "gm-train-static-camera = gm_estimator.static_camera.train:main",
            "gm-eval-static-camera = gm_estimator.static_camera.evaluate:main",
            "gm-train-known-camera = gm_estimator.known_camera.train:main",
            "gm-eval-known-camera = gm_estimator.known_camera.evaluate:main",
        ],
    },
)
