"""open_robot(url): pick the Robot implementation by URL scheme, like serial_for_url.

Schemes come from the ``beliefbot.robots`` entry-point group (so this layer never imports the
simulator), plus any registered at run time with ``register_scheme``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from importlib.metadata import entry_points
from urllib.parse import parse_qsl

from .base import Robot
from .errors import RobotURLError

#: what each known scheme's URL looks like, for error messages
SCHEME_FORMS = {
    "sim": "sim:WORLD or sim:PATH/world.toml[?seed=N&robot=TYPE&...]",
    "serial": "serial:///dev/ttyUSB0[?baud=9600&robot=TYPE]",
    "tcp": "tcp://HOST:PORT[?robot=TYPE]",
    "replay": "replay:PATH/log.jsonl",
}

_runtime: dict[str, Callable[..., Robot]] = {}
_SCHEME = re.compile(r"^([a-z][a-z0-9+.-]*):(.*)$", re.IGNORECASE)


def register_scheme(scheme: str, factory: Callable[..., Robot], form: str | None = None) -> None:
    """Make ``open_robot`` hand URLs of ``scheme`` to ``factory(url, **kwargs)``."""
    _runtime[scheme.lower()] = factory
    if form:
        SCHEME_FORMS.setdefault(scheme.lower(), form)


def available_schemes() -> dict[str, Callable[..., Robot] | object]:
    found: dict[str, object] = {ep.name: ep for ep in entry_points(group="beliefbot.robots")}
    found.update(_runtime)
    return found


def _forms(schemes) -> str:
    return ", ".join(SCHEME_FORMS.get(s, f"{s}:...") for s in sorted(schemes))


def split_url(url: str) -> tuple[str, str]:
    """(scheme, rest) of a robot URL, or RobotURLError."""
    match = _SCHEME.match(url.strip()) if isinstance(url, str) else None
    if not match or not match.group(2):
        raise RobotURLError(f"malformed robot URL {url!r}; expected one of: {_forms(available_schemes())}")
    return match.group(1).lower(), match.group(2)


def split_query(rest: str) -> tuple[str, dict[str, str]]:
    """'path?a=1&b=2' -> ('path', {'a': '1', 'b': '2'})."""
    body, _, query = rest.partition("?")
    return body, dict(parse_qsl(query, keep_blank_values=True, strict_parsing=False))


def open_robot(url: str, **kwargs) -> Robot:
    """Open the robot a URL names: sim:, serial://, tcp://, replay:, or a registered scheme."""
    scheme, _ = split_url(url)
    schemes = available_schemes()
    if scheme not in schemes:
        raise RobotURLError(f"unknown robot URL scheme '{scheme}' in {url!r}; expected one of: "
                            f"{_forms(schemes)}")
    factory = schemes[scheme]
    if not callable(factory):
        factory = factory.load()
    return factory(url, **kwargs)
