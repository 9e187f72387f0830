"""Errors the parsing stage raises for things a user can cause (bad schema, unknown value, bad input file)."""
from __future__ import annotations

from core.errors import MissingFileError, SportscapError, UserInputError

__all__ = ["ParsingError", "SchemaError", "AttributeValueError", "ParseInputError", "ModelFileError",
           "MissingFileError", "UserInputError"]


class ParsingError(SportscapError):
    """Base of the parsing stage's user errors."""


class SchemaError(ParsingError):
    """An attribute schema file is malformed or inconsistent."""


class AttributeValueError(ParsingError):
    """An attribute value, a combination of values or a label that the schema does not allow."""

    exit_code = 2


class ParseInputError(ParsingError):
    """A motion file to parse (fit, inference output, data set) is unreadable or holds no usable motion."""


class ModelFileError(ParsingError):
    """A parsing model folder or checkpoint is missing, damaged or from a newer sportscap."""
