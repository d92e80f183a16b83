from setuptools import find_packages, setup

package_name = "eha_plant_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="eha-ftc maintainers",
    maintainer_email="maintainers@eha-ftc.invalid",
    description="EHA plant model, stiff integrator, sensor fault injector and plant_sim node",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "plant_sim = eha_plant_sim.plant_node:main",
        ],
    },
)
