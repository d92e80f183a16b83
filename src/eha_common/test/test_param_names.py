"""Node and parameter names given by users (eha_common.param_names): `NAME=VALUE` and `NAME:=VALUE` alike,
unknown nodes and parameters refused with a did-you-mean naming where they came from, params-file sections
matched by rcl's rules (checked against rclpy itself) and refused when they address no node."""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.node import Node

from eha_common import testing
from eha_common.errors import ConfigFileError, ParameterError, RosArgumentError, UnknownNodeError, UnknownParameterError
from eha_common.param_names import (
    EHA_NODES,
    check_param_names,
    check_ros_args,
    check_section_keys,
    params_file_overrides,
    parse_node_overrides,
    parse_param_items,
    section_matches,
    section_node,
    split_assignment,
)
from eha_common.schema import load_params_file


def test_both_spellings_give_the_same_pair() -> None:
    assert split_assignment("observer.detector.kappa=0.02") == ("observer.detector.kappa", "0.02")
    assert split_assignment("observer.detector.kappa:=0.02") == ("observer.detector.kappa", "0.02")
    assert split_assignment("a:=x=y") == ("a", "x=y")  # the value may hold '=' itself
    assert split_assignment("no_value") is None
    eq = parse_node_overrides(["observer.detector.kappa=0.02", "plant_sim.faults.names=[a, b]", "controller.x=true"])
    ros = parse_node_overrides(
        ["observer.detector.kappa:=0.02", "plant_sim.faults.names:=[a, b]", "controller.x:=true"]
    )
    assert (
        eq
        == ros
        == {"observer": {"detector.kappa": 0.02}, "plant_sim": {"faults.names": ["a", "b"]}, "controller": {"x": True}}
    )
    assert isinstance(ros["observer"]["detector.kappa"], float)
    assert ros.origin("observer", "detector.kappa") == "-p 'observer.detector.kappa:=0.02'"
    assert parse_param_items(["detector.kappa:=0.05", "detector.persistence=3"]) == {
        "detector.kappa": (0.05, "-p 'detector.kappa:=0.05'"),
        "detector.persistence": (3, "-p 'detector.persistence=3'"),
    }


@pytest.mark.parametrize(
    ("item", "parts"),
    [
        (
            "obsrver.detector.kappa=0.02",
            [
                "-p 'obsrver.detector.kappa=0.02'",
                "unknown node 'obsrver'",
                "did you mean 'observer'?",
                "nodes: controller, ftc_switch, observer, plant_sim",
            ],
        ),
        ("obsrver.detector.kappa:=0.02", ["unknown node 'obsrver'", "did you mean 'observer'?"]),
        ("ftc_swich.enabled=false", ["unknown node 'ftc_swich'", "did you mean 'ftc_switch'?"]),
    ],
)
def test_unknown_node_is_refused_with_did_you_mean(item: str, parts: list[str]) -> None:
    with pytest.raises(UnknownNodeError) as info:
        parse_node_overrides([item])
    for part in parts:
        assert part in str(info.value)
    assert isinstance(info.value, ParameterError)  # the CLI's exit 2


def test_parameter_where_a_node_is_expected_names_its_node() -> None:
    names = {"observer": {"detector.kappa"}, "controller": {"output_limit"}}
    with pytest.raises(UnknownNodeError, match=r"unknown node 'detector' \(did you mean 'observer\.detector\.kappa'\?"):
        parse_node_overrides(["detector.kappa=0.02"], names)
    with pytest.raises(UnknownNodeError, match=r"-p 'detector\.kappa=0\.02': unknown node 'detector'; nodes:"):
        parse_node_overrides(["detector.kappa=0.02"])  # no parameter table: the node list only


@pytest.mark.parametrize("item", ["observer.detector.kappa", "observer=1", "observer.=1", ".kappa=1"])
def test_malformed_item_is_named(item: str) -> None:
    with pytest.raises(ParameterError, match=r"must look like NODE\.PARAM=VALUE or NODE\.PARAM:=VALUE"):
        parse_node_overrides([item])
    with pytest.raises(ParameterError, match="value is not valid YAML"):
        parse_node_overrides(["observer.x=[1"])


def test_unknown_parameter_names_its_origin() -> None:
    known = {"detector.kappa", "detector.persistence"}
    check_param_names("observer", ["detector.kappa"], known, "here")
    with pytest.raises(UnknownParameterError) as info:
        check_param_names("observer", ["detector.kapa"], known, lambda n: f"-p 'observer.{n}=1'")
    assert str(info.value).startswith(
        "-p 'observer.detector.kapa=1': unknown parameter 'detector.kapa' for node 'observer'"
    )
    assert "(did you mean 'detector.kappa'?); known: detector.kappa, detector.persistence" in str(info.value)


# rclpy's own matching is the reference: each section sets parameter `sec_<i>`; a node created with the file
# and `automatically_declare_parameters_from_overrides` holds exactly the `sec_<i>` of the sections rcl applied.
KEYS = ["/**", "/*", "observer", "/observer", "/ns/observer", "/**/observer", "/ns/*", "/**/ns/observer", "controller"]


@pytest.mark.ros
@pytest.mark.parametrize(("name", "namespace"), [("observer", "/"), ("observer", "/ns"), ("observer", "/a/ns")])
def test_section_matching_is_rcls(tmp_path: Path, name: str, namespace: str) -> None:
    f = tmp_path / "p.yaml"
    f.write_text("".join(f"{k}:\n  ros__parameters:\n    sec_{i}: {i}\n" for i, k in enumerate(KEYS)))
    with testing.private_context() as ctx:
        node = Node(
            name,
            namespace=namespace,
            context=ctx,
            cli_args=["--ros-args", "--params-file", str(f)],
            automatically_declare_parameters_from_overrides=True,
        )
        try:
            applied = {p for p in node._parameters if p.startswith("sec_")}
            fqn = node.get_fully_qualified_name()
        finally:
            node.destroy_node()
    ours = {f"sec_{i}" for i, k in enumerate(KEYS) if section_matches(k, fqn)}
    assert ours == applied, fqn
    assert applied  # the reference applied something: the test can tell the cases apart


def test_root_node_reads_its_sections_in_file_order(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text(
        "/**:\n  ros__parameters: {a: 1, b: 1, c: 1}\n"
        "observer:\n  ros__parameters: {b: 2}\n"
        "/**/observer:\n  ros__parameters: {c: 3}\n"
        "controller:\n  ros__parameters: {a: 9}\n"
    )
    assert load_params_file(f, "observer") == {"a": 1, "b": 2, "c": 3}
    assert load_params_file(f, "controller") == {"a": 9, "b": 1, "c": 1}
    ov = params_file_overrides(f)
    assert ov["observer"] == {"a": 1, "b": 2, "c": 3} and ov["controller"] == {"a": 9, "b": 1, "c": 1}
    assert ov.origin("observer", "c") == f"parameter file {f}, section '/**/observer'"
    assert set(ov) == set(EHA_NODES)  # the wildcard reaches every node
    # The offline reader knows no namespace: a namespaced section of the node applies too (rcl would need the
    # node in /ns); the run's own reader (params_file_overrides) takes the nodes at the root, as eha run starts them.
    ns = tmp_path / "ns.yaml"
    ns.write_text("/**:\n  ros__parameters: {a: 1}\n/ns/observer:\n  ros__parameters: {a: 5}\n")
    assert load_params_file(ns, "observer") == {"a": 5}
    assert params_file_overrides(ns)["observer"] == {"a": 1}


@pytest.mark.parametrize(
    ("key", "hint"),
    [
        ("obsrver", " (did you mean 'observer'?)"),
        ("/obsrver", " (did you mean 'observer'?)"),
        ("/ns/obsrver", " (did you mean 'observer'?)"),
        ("/**/contoller", " (did you mean 'controller'?)"),
        ("detector", ""),
    ],
)
def test_section_naming_no_node_is_refused(tmp_path: Path, key: str, hint: str) -> None:
    f = tmp_path / "p.yaml"
    f.write_text(f"observer:\n  ros__parameters: {{a: 1}}\n{key}:\n  ros__parameters: {{detector: {{kappa: 0.02}}}}\n")
    for call in (lambda: load_params_file(f, "observer"), lambda: params_file_overrides(f)):
        with pytest.raises(UnknownNodeError) as info:
            call()
        msg = str(info.value)
        assert msg.startswith(f"parameter file {f}: section '{key}' names no known node{hint}")
        assert msg.endswith("nodes: controller, ftc_switch, observer, plant_sim")
        assert isinstance(info.value, ConfigFileError)  # a node's start-up check exits 2 on it


def test_wildcards_and_known_nodes_pass() -> None:
    doc = {k: {"ros__parameters": {}} for k in ["/**", "/*", "/ns/*", "plant_sim", "/ftc_switch", "/a/b/controller"]}
    check_section_keys(doc, "f.yaml")
    assert [section_node(k) for k in doc] == [None, None, None, "plant_sim", "ftc_switch", "controller"]
    check_section_keys({"my_driver": {}}, "f.yaml", (*EHA_NODES, "my_driver"))


def test_node_ros_arguments(tmp_path: Path) -> None:
    good = tmp_path / "good.yaml"
    good.write_text("/**:\n  ros__parameters: {}\nobserver:\n  ros__parameters: {}\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text("obsrver:\n  ros__parameters: {}\n")
    check_ros_args(["observer", "--ros-args", "--params-file", str(good), "-p", "detector.kappa:=0.02"])
    check_ros_args(["observer", "--ros-args", "-p", "observer:detector.kappa:=0.02", "-p", "/**:x:=1"])
    with pytest.raises(UnknownNodeError, match=r"section 'obsrver' names no known node \(did you mean 'observer'\?\)"):
        check_ros_args(["observer", "--ros-args", "--params-file", str(bad)])
    # a node renamed on the command line may have its own section
    renamed = tmp_path / "renamed.yaml"
    renamed.write_text("observer_b:\n  ros__parameters: {}\n")
    check_ros_args(["observer", "--ros-args", "-r", "__node:=observer_b", "--params-file", str(renamed)])
    with pytest.raises(
        UnknownNodeError, match=r"-p 'obsrver:detector\.kappa:=0\.02': unknown node 'obsrver' \(did you mean"
    ):
        check_ros_args(["observer", "--ros-args", "-p", "obsrver:detector.kappa:=0.02"])
    with pytest.raises(RosArgumentError, match=r"ROS arguments take ':=': -p detector\.kappa:=0\.02"):
        check_ros_args(["observer", "--ros-args", "-p", "detector.kappa=0.02"])
    check_ros_args(["observer", "-p", "not_a_ros_arg"])  # outside --ros-args: the program's own argument
