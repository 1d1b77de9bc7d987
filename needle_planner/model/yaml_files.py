"""YAML loading that reads JSON numbers as JSON does.

PyYAML follows YAML 1.1, where 3e-2 and 1.0e3 (no dot, or no sign in the exponent) are strings;
scenario and calibration files may be JSON, so those are floats here.
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml


class _Loader(yaml.SafeLoader):
    pass


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def load_yaml(text: str):
    """Parse YAML text (or JSON) with exponent numbers as floats."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


def load_yaml_file(path: Path, error: type[ValueError], what: str = "it"):
    """Parse a YAML file; `error` (naming the file) when it cannot be read or parsed. `what`
    the file is, for the message ("cannot read a calibration: ...")."""
    try:
        return load_yaml(path.read_text())
    except OSError as failure:
        raise error(f"{path}: cannot read {what}: {failure.strerror}") from None
    except yaml.YAMLError as failure:
        raise error(f"{path}: not valid YAML: {failure}") from None
