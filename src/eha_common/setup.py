from glob import glob

from setuptools import find_packages, setup

package_name = "eha_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # The base package installs every default parameter file (config_dir() looks here).
        ("share/" + package_name + "/config", sorted(glob("../../config/*.yaml"))),
        # Sensor-fault definitions (the seed's cases), usable as --params-file of plant_sim.
        ("share/" + package_name + "/config/faults", sorted(glob("../../config/faults/*.yaml"))),
        # Fast DDS profile the graph runner uses (larger shared-memory queues, short heartbeat).
        ("share/" + package_name + "/config/dds", sorted(glob("../../config/dds/*.xml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="eha-ftc maintainers",
    maintainer_email="maintainers@eha-ftc.invalid",
    description="eha topic/QoS contract, parameter schema, node main, safety helpers and node test rig",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
