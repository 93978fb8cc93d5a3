"""ament_python package for gamma_loc (also a plain pip-installable package)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "gamma_loc"

NODES = {
    "camera_driver": "gamma_loc.nodes.camera_driver:main",
    "mlem_imager": "gamma_loc.nodes.mlem_imager:main",
    "radiation_mapper": "gamma_loc.nodes.radiation_mapper:main",
    "fim_planner": "gamma_loc.nodes.fim_planner:main",
    "sim_robot": "gamma_loc.nodes.sim_robot:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["gamma_loc", "gamma_loc.*", "msg_adapters", "msg_adapters.*"]),
    package_data={"gamma_loc": ["py.typed", "system_model/responses.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (
            f"share/{PACKAGE}/config",
            glob("config/*.yaml") + glob("config/*.rviz") + glob("config/*.json"),
        ),
        (f"share/{PACKAGE}/config/scenarios", glob("config/scenarios/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="gamma_loc maintainers",
    maintainer_email="maintainers@gamma-loc.invalid",
    description="3D gamma-ray source localization with a Compton camera (ROS 2 Jazzy)",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [f"{name}={target}" for name, target in NODES.items()]
        + ["gamma-loc=gamma_loc.cli:main"],
    },
)
