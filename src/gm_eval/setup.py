from setuptools import find_packages, setup

PACKAGE = "gm_eval"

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
    description="Metrics, evaluator node, PFST-style bag generator, graph runner, benchmarks.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            'gm-player = gm_eval.player:main',
            'gm-recorder = gm_eval.recorder:main',
            'gm-graph = gm_eval.graph:main',
            'gm-synth = gm_eval.synth_cli:main',
            'gm-run = gm_eval.run:main',
            'gm-score = gm_eval.score:main',
            'gm-evaluator = gm_eval.evaluator_node:main',
            'gm-bench = gm_eval.bench:main',
            'gm-report = gm_eval.report:main',
            'gm-export = gm_eval.export:main',
            'gm-estimate = gm_eval.offline:main',
            'gm-live = gm_eval.live:main',
            'gm-camera-sim = gm_eval.camera_sim:main',
        ],
    },
)
