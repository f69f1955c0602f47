"""The command line's renderer flags, generated from the renderer registry, and ``fieldscope renderers``.

Every option of every renderer (:class:`~fieldscope.render.renderers.RendererOptions`) becomes one flag;
options of the same name in several renderers share it. A flag given without ``--renderer`` picks the
renderer: the session's when it has the option, else the first (in ``fieldscope renderers`` order) that
has every option given.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from .errors import InvalidParameterError
from .render import renderers
from .render.renderers.base import option_controls


@dataclass
class Flag:
    """One command-line flag and the renderer options it sets."""

    flag: str
    control: dict  # the option as :func:`~fieldscope.render.renderers.base.option_controls` describes it
    owners: list[str]

    @property
    def option(self) -> str:
        return self.control["option"]

    @property
    def dest(self) -> str:
        return "renderer_" + self.flag.lstrip("-").replace("-", "_")


def flags() -> dict[str, Flag]:
    """Every renderer option's flag, in registry order."""
    out: dict[str, Flag] = {}
    for name in renderers.names():
        for control in option_controls(renderers.get(name).options):
            flag = control["flag"]
            if flag in out:
                if out[flag].option != control["option"]:
                    raise ValueError(f"{flag} names option {control['option']} of {name} and {out[flag].option}")
                out[flag].owners.append(name)
            else:
                out[flag] = Flag(flag, control, [name])

    return out


def _argument(f: Flag) -> dict:
    """``add_argument`` keywords for a flag, from its option's type and description."""
    c = f.control
    where = ", ".join(f.owners)
    text = f"{where}: {c['description']}"
    if c["type"] == "bool":
        if f.flag.startswith("--no-"):
            return dict(action="store_const", const=False, help=f"{where}: turn off {c['description']}")
        return dict(choices=["on", "off"], help=f"{text} (default {'on' if c['default'] else 'off'})")
    default = "" if c["default"] is None else f" (default {c['default']})"
    if c["type"] == "choice":
        return dict(choices=c["choices"], help=text + default)
    return dict(
        type={"int": int, "float": float}[c["type"]], metavar=f.option.upper().replace("_", ""), help=text + default
    )


def add_arguments(group) -> None:
    """Add ``--renderer`` and every renderer option's flag to an argparse group."""
    group.add_argument(
        "--renderer",
        choices=renderers.names(),
        metavar="NAME",
        help="; ".join(f"{n}: {renderers.get(n).summary}" for n in renderers.names())
        + "; default: the best for the field and mode (`fieldscope renderers` lists them)",
    )
    for f in flags().values():
        group.add_argument(f.flag, dest=f.dest, **_argument(f))


def renderer_spec(a, session_renderer, preset_changed: bool):
    """``render.renderer`` as the arguments ``a`` set it over the session's (options or ``None``): a new
    preset (or renderer) resets the options the preset sets, unless given."""
    given = {}
    for f in flags().values():
        value = getattr(a, f.dest, None)
        if value is not None:
            given[f.flag] = (f, value == "on" if f.control["type"] == "bool" and isinstance(value, str) else value)
    session = session_renderer.model_dump() if session_renderer is not None else None
    name = a.renderer
    if name is None and given:
        owners = [set(f.owners) for f, _ in given.values()]
        if session is not None and all(session["name"] in o for o in owners):
            name = session["name"]
        else:
            name = next((n for n in renderers.names() if all(n in o for o in owners)), None)
            if name is None:
                raise InvalidParameterError(f"{', '.join(given)} are options of different renderers")
    if name is None:
        if session is None or not preset_changed:
            return session
        name = session["name"]
    for flag, (f, _) in given.items():
        if name not in f.owners:
            raise InvalidParameterError(f"{flag} is an option of {', '.join(f.owners)}, not of renderer '{name}'")
    options = renderers.get(name).options
    spec = dict(session) if session is not None and session["name"] == name else {"name": name}
    if preset_changed or a.renderer is not None:
        spec.update(dict.fromkeys(options.preset_fields))
    spec.update({f.option: value for f, value in given.values()})
    return spec


def cmd_renderers(a) -> int:
    """``fieldscope renderers``: the renderers, the field kinds and modes each draws, and their options."""
    from .fields import convert

    rows = []
    for name in renderers.names():
        r = renderers.get(name)
        via = sorted({src for src, dst in convert.CONVERSIONS if dst in r.kinds and src not in r.kinds})
        options = {k: v.default for k, v in r.options.model_fields.items() if k != "name"}
        rows.append(
            dict(name=name, kinds=list(r.kinds), converts=via, modes=list(r.modes), options=options, summary=r.summary)
        )
    if a.json:
        print(json.dumps(rows))
        return 0
    width = max(len(row["name"]) for row in rows)
    for row in rows:
        kinds = ", ".join(row["kinds"]) + (f" (and {', '.join(row['converts'])}, converted)" if row["converts"] else "")
        print(f"{row['name']:<{width}}  kinds: {kinds}; modes: {', '.join(row['modes'])}")
        print(f"{'':<{width}}  {row['summary']}")
        if row["options"]:
            print(f"{'':<{width}}  options: " + ", ".join(f"{k}={v}" for k, v in row["options"].items()))
    return 0
