"""How the command line reads each kind of value from text (argparse types), and its help formatter."""

from __future__ import annotations

import argparse
import json
import textwrap
from collections.abc import Callable

import silenv.optimizers as optimizers
from silenv.core.exceptions import SilenvError
from silenv.rendering import parse_resolution

__all__ = ["seed_arg", "json_object", "whole_numbers", "magnification", "noise_arg", "frames_arg", "switch",
           "optimizer_arg", "cameras_arg", "names_from", "resolution_list", "Help"]


def cameras_arg(text: str) -> int | str | list[str]:
    """A camera count, a calibration file or camera name, or comma-separated camera names."""
    if text.isascii() and text.isdigit():  # not '³', which isdigit() also takes: that is a camera's name
        return int(text)
    if "," in text:
        return [t.strip() for t in text.split(",") if t.strip()]
    return text


def seed_arg(text: str) -> int:
    """A seed: a whole number of at least 0 (numpy's generators take no negative seed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 0, got {value}")
    return value


def json_object(text: str) -> dict:
    """A JSON object (settings, options)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc.msg}); a JSON object reads '{{\"name\": value}}'") \
            from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("must be a JSON object: '{\"name\": value}'")
    return value


def whole_numbers(text: str) -> list[int]:
    """Comma-separated whole numbers of at least 1."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated whole numbers, e.g. 1,2,3; got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"must be whole numbers of at least 1, got {text!r}")
    return values


def magnification(text: str) -> int:
    """A picture's pixel magnification, 1 to 16."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 1 <= value <= 16:
        raise argparse.ArgumentTypeError(f"must be from 1 to 16, got {value}")
    return value


def noise_arg(text: str) -> str | dict:
    """A noise level name, or a JSON object of noise settings."""
    return json_object(text) if text.lstrip().startswith("{") else text


def frames_arg(text: str) -> int | None:
    """A frame count, or ``all``: the motion's own length (a recording to its end)."""
    if text == "all":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of frames or 'all', got {text!r}") from None


def switch(text: str) -> bool:
    """``on`` or ``off`` (also true/false, yes/no, 1/0) as a bool."""
    value = {"on": True, "true": True, "yes": True, "1": True, "off": False, "false": False, "no": False,
             "0": False}.get(text.strip().lower())
    if value is None:
        raise argparse.ArgumentTypeError(f"must be on or off, got {text!r}")
    return value


def optimizer_arg(text: str) -> str:
    """An optimiser: one of silenv's (a fixed set), a nevergrad one (``nevergrad:NAME``), a trained policy
    (``sb3:FOLDER``) or a learned proposal network (``learned:FOLDER``)."""
    if text in optimizers.available() or text.startswith(("nevergrad:", "sb3:", "learned:")):
        return text
    choices = ", ".join(repr(n) for n in optimizers.available())
    raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {choices}, or nevergrad:NAME, "
                                     "sb3:FOLDER or learned:FOLDER)")


def names_from(what: str, known: Callable[[], list[str]]) -> Callable[[str], list[str]]:
    """An argparse type: comma-separated names, each one of ``known()``."""
    def parse(text: str) -> list[str]:
        names = [t.strip() for t in text.split(",") if t.strip()]
        if not names or any(n not in known() for n in names):
            raise argparse.ArgumentTypeError(f"must be comma-separated {what} from {', '.join(known())}; got {text!r}")
        return names

    return parse


def resolution_list(text: str) -> list[tuple[int, int]]:
    """Comma-separated resolutions, WIDTHxHEIGHT each."""
    try:
        return [parse_resolution(r) for r in text.split(",")]
    except SilenvError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class Help(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each flag's default from the code (flags whose help already states it are left as they are)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if "(default:" in text or action.default in (None, False, argparse.SUPPRESS) or not action.option_strings:
            return text
        return f"{text} (default: %(default)s)"

    def _split_lines(self, text: str, width: int) -> list[str]:
        # names such as hierarchical-greedy stay whole on one line
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)
