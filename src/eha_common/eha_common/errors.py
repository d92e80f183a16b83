"""Exceptions shared by every eha package: the base class and the parameter-schema errors."""

from __future__ import annotations


class EhaError(Exception):
    """Base class of every error raised by the eha-ftc cores."""


class ParameterError(EhaError, ValueError):
    """A parameter is invalid; the message names it and what is allowed."""


class UnknownParameterError(ParameterError):
    """A parameter name is not in the node's schema (a typo must not be ignored)."""


class MissingParameterError(ParameterError):
    """A required parameter has no value."""


class ConfigFileError(EhaError):
    """A parameter file cannot be read or does not have the `node: ros__parameters:` layout."""


class UnknownNodeError(ParameterError, ConfigFileError):
    """Parameters (a `-p NODE.PARAM=VALUE` item, a params-file section) name a node that does not exist."""


class RosArgumentError(ParameterError, ConfigFileError):
    """A node's ROS arguments cannot be read as written (e.g. `-p NAME=VALUE` where rcl needs `:=`)."""


class InvalidCommandError(EhaError, ValueError):
    """A motor command given to the plant core is not a finite voltage (filter it with CommandGuard)."""


class WireError(EhaError, ValueError):
    """A payload is not a valid CDR encoding of the expected message type; the message names the field."""
