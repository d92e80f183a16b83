from setuptools import find_packages, setup

package_name = "eha_observer"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # config/observer.yaml is installed with the other defaults by eha_common (config_dir()).
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="eha-ftc maintainers",
    maintainer_email="maintainers@eha-ftc.invalid",
    description="EKBUIO state and sensor-fault observer, fault detector and the observer node",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "observer = eha_observer.observer_node:main",
        ],
    },
)
