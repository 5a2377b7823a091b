"""``silenv track``'s flags, made from the run description and the glossary: no second table of the settings.

Each field of :class:`~silenv.tracking.config.RunConfig` is a flag: its name is the field's with dashes
(or the glossary entry's ``flag``: ``--budget`` for ``renders_per_frame``), its help the glossary's
meaning with what it can name and RunConfig's default, its value read by the kind of the field's type
(JSON for mappings, on/off for switches) and checked against the field's ``choices``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from collections.abc import Callable
from typing import Any, NamedTuple

import silenv.optimizers as optimizers
from silenv.cli.args import cameras_arg, frames_arg, json_object, noise_arg, optimizer_arg, switch
from silenv.core.exceptions import OptionError
from silenv.input.real import REAL_INPUTS
from silenv.input.sequences import RECORDINGS
from silenv.model.scene import available_scenes, scripted_motions
from silenv.output import glossary
from silenv.tracking.config import RunConfig

__all__ = ["Flag", "TRACK_FLAGS", "TRACK_FIELDS", "flag_help", "track_config", "naming_flags", "add_run_flags"]


class Flag(NamedTuple):
    """One run flag: the RunConfig field it sets, how its value is read from text, its fixed choices."""

    field: str
    parse: Callable[[str], Any]
    choices: list[str] | None


# how a value is read, by the type a RunConfig field is annotated with
_BY_TYPE: dict[str, Callable[[str], Any]] = {
    "str": str, "int": int, "float": float, "bool": switch, "int | None": int, "float | None": float,
    "str | None": str, "dict[str, Any]": json_object, "dict[str, float]": json_object,
    "int | str | list[str]": cameras_arg, "str | dict[str, float] | None": noise_arg,
}
# fields whose text means more than their type: a frame count or "all"; an optimiser of any registry
_BY_FIELD: dict[str, Callable[[str], Any]] = {"frames": frames_arg, "optimizer": optimizer_arg}


def _flags() -> dict[str, Flag]:
    out = {}
    for f in dataclasses.fields(RunConfig):
        entry = next(e for e in glossary.CONFIG_FIELDS if e.name == f.name)
        name = entry.flag or "--" + f.name.replace("_", "-")
        choices = f.metadata.get("choices")
        out[name] = Flag(f.name, _BY_FIELD.get(f.name) or _BY_TYPE[str(f.type)],
                         list(choices()) if choices else None)
    return out


TRACK_FLAGS: dict[str, Flag] = _flags()
# argparse dest -> RunConfig field
TRACK_FIELDS = {flag[2:].replace("-", "_"): f.field for flag, f in TRACK_FLAGS.items()}


def add_run_flags(parser: argparse.ArgumentParser, flags: list[str] | None = None, defaults: bool = False) -> None:
    """Add the run flags (all, or those named) to ``parser``; with ``defaults`` their default is RunConfig's,
    else an unset flag leaves the setting to ``--config`` or RunConfig."""
    d = RunConfig()
    for name in flags or list(TRACK_FLAGS):
        f = TRACK_FLAGS[name]
        parser.add_argument(name, type=f.parse, choices=f.choices,
                            default=getattr(d, f.field) if defaults else argparse.SUPPRESS, help=flag_help(name),
                            metavar="on|off" if f.parse is switch else None)


def _listing(field: str) -> str:
    """What a setting can name, from the code that knows (scenes, motions, presets)."""
    if field == "scene":
        return f"; built-in: {', '.join(available_scenes())}"
    if field == "sequence":
        motions = "; ".join(f"{scene}: {', '.join(names)}" for scene, names in scripted_motions().items())
        return f"; scripted: {motions}"
    if field == "optimizer":
        return f"; silenv's: {', '.join(optimizers.available())}; nevergrad's, e.g. nevergrad:NGOpt, " \
               "nevergrad:TwoPointsDE (pip install 'silenv[nevergrad]')"
    if field == "preset":
        presets = "; ".join(f"{name}: {', '.join(sorted(info['presets']))}" for name in optimizers.available()
                            if (info := optimizers.describe(name))["presets"])
        return f"; presets: {presets}"
    return ""


def flag_help(flag: str) -> str:
    """A run flag's help: the setting's meaning (silenv.output.glossary), what it can name, and RunConfig's default.

    A meaning's "(null: X)" says what an unset value does; a flag cannot be null, so X shows as the default
    where nothing is set by default.
    """
    field = TRACK_FLAGS[flag].field
    entry = glossary.describe("summary.json", f"config.{field}")
    assert entry is not None, field  # the suite checks every setting is documented
    unset = re.search(r" \(null: ([^)]*)\)", entry.meaning)
    meaning = entry.meaning.replace(unset.group(0), "") if unset else entry.meaning
    value = getattr(RunConfig(), field)
    if isinstance(value, bool):
        shown = "on" if value else "off"
    elif value is None or value == {}:
        shown = unset.group(1) if unset else "none"
    else:
        shown = json.dumps(value) if isinstance(value, dict) else f"{value:g}" if isinstance(value, float) else value
    return f"{meaning}{_listing(field)} (default: {shown})".replace("%", "%%")  # argparse %-formats help


def track_config(args: argparse.Namespace) -> RunConfig:
    """The run ``silenv track`` was asked for: ``--config`` (or the defaults), then the flags given."""
    base = RunConfig.from_file(args.config) if args.config else RunConfig()
    given = {field: getattr(args, dest) for dest, field in TRACK_FIELDS.items() if hasattr(args, dest)}
    sources = [kind for kind in (*RECORDINGS, *REAL_INPUTS) if hasattr(args, kind)]
    if len(sources) + ("sequence" in given) > 1:
        raise OptionError("give one of --sequence, --bvh, --leap, --masks and --video: each says what to track")
    for kind in sources:
        given["sequence"] = f"{kind}:{getattr(args, kind)}"
        if kind in RECORDINGS and "scene" not in given and not args.config:  # the scene the recording is made for
            given["scene"] = {"bvh": "body", "leap": "hand"}[kind]
    try:
        return base.replace(**given)
    except OptionError as exc:
        raise naming_flags(exc, given) from None


def naming_flags(exc: OptionError, given: dict[str, Any]) -> OptionError:
    """``exc`` with the flag the user typed named beside each run setting its message names."""
    message = str(exc)
    for dest, field in TRACK_FIELDS.items():
        if f"run setting {field!r}" in message and field in given:
            flag = f"--{dest.replace('_', '-')}"
            message = message.replace(f"run setting {field!r}", f"{flag} (run setting {field!r})")
    return OptionError(message)


