"""Method registry: methods are found through the entry-point group ``plantbench.methods``.

plantbench never imports a method by name; built-ins are registered in pyproject.toml exactly
like a third-party package would register its own.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from plantbench.bench.method import Method
from plantbench.errors import UserError

GROUP = "plantbench.methods"


def available() -> dict[str, str]:
    """Registered method names -> 'module:Class'."""
    return {ep.name: ep.value for ep in entry_points(group=GROUP)}


def get_method(name: str) -> type[Method]:
    """The Method class registered as ``name``. ``BASE+WRAPPER`` (e.g. ``gs+imc``) is the
    registered wrapper's ``wrap(BASE class)``: the motion compensation around any method."""
    if "+" in name:
        base, wrapper = name.rsplit("+", 1)
        wcls = get_method(wrapper)
        if not callable(getattr(wcls, "wrap", None)):
            raise UserError(f"method {wrapper!r} cannot wrap another method", fix="use e.g. gs+imc")
        return wcls.wrap(get_method(base))
    for ep in entry_points(group=GROUP):
        if ep.name == name:
            cls = ep.load()
            if not (isinstance(cls, type) and issubclass(cls, Method)):
                raise UserError(f"entry point {ep.value} is not a plantbench Method",
                                fix="register a subclass of plantbench.bench.method.Method")
            return cls
    names = ", ".join(sorted(available())) or "none"
    raise UserError(f"unknown method {name!r} (registered: {names})",
                    fix="pick a registered method or install the package that provides it")
