"""Typed configs from plain mappings: every value is checked against its field's annotation.

:func:`config_from_dict` builds a config dataclass from a mapping (a YAML section, a checkpoint's
stored config, CLI overrides). Unknown keys are errors that list the valid ones; each value must
fit its field's type annotation (see :func:`coerce_value`), so ``optim.lr=abc`` or
``train.max_steps=2.5`` fail with one message naming the key, the value and the expected type
instead of a ``TypeError`` deep inside the code. Every error is a
:class:`~hogan.utils.errors.ConfigError` (a ``ValueError``); the ones the built-in code raised as
``TypeError`` / ``KeyError`` before are also that (:class:`ConfigTypeError`, :class:`ConfigKeyError`).

Messages name the key with the config section's dotted path: the ``where`` argument, or, for code
that does not pass one (the model presets, the loss config), the section set by
:func:`config_section` around the call.

Command lines: :class:`ArgumentParser` is the parser of the entry points. Its usage mistakes are a
:class:`~hogan.utils.errors.ConfigError` (one ``error: ...`` line through
:func:`hogan.utils.cli.run_cli`), and with :meth:`ArgumentParser.add_overrides` the ``key=value``
config overrides may stand anywhere among the options.
"""
from __future__ import annotations

import argparse
import collections.abc
import contextlib
import contextvars
import dataclasses
import functools
import math
import re
import sys
import typing
from typing import Any, Iterator, List, Mapping, Optional, Sequence, Tuple

from hogan.utils.errors import ConfigError, HoganError

__all__ = ["config_from_dict", "coerce_value", "describe_type", "config_section", "as_config_error",
           "ConfigTypeError", "ConfigKeyError", "is_override", "split_overrides", "ArgumentParser"]


class ConfigTypeError(ConfigError, TypeError):
    """A config error where the code raised ``TypeError`` before (a section that is not a mapping,
    an unknown dataset argument): both ``except ConfigError`` and ``except TypeError`` catch it."""


class ConfigKeyError(ConfigError, KeyError):
    """A config error where the code raised ``KeyError`` before (an unknown dataset name); its
    message is printed without the quotes ``KeyError`` adds."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def as_config_error(exc: BaseException) -> ConfigError:
    """``exc`` (a ``ValueError`` / ``TypeError`` / ``KeyError`` raised while checking a config) as
    a :class:`ConfigError` of the same built-in kind and message; a ``HoganError`` is returned as is."""
    if isinstance(exc, HoganError):
        return exc
    msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
    if isinstance(exc, KeyError):
        return ConfigKeyError(msg)
    if isinstance(exc, TypeError):
        return ConfigTypeError(msg)
    return ConfigError(msg)


#: (dotted section name, class it names) set by :func:`config_section`.
_SECTION: contextvars.ContextVar[Optional[Tuple[str, type]]] = contextvars.ContextVar("hogan_config_section",
                                                                                      default=None)


@contextlib.contextmanager
def config_section(where: str, cls: type) -> Iterator[None]:
    """Within the block, :func:`config_from_dict` calls for ``cls`` without ``where`` name their keys
    ``<where>.<key>`` (e.g. ``model.generator`` around ``GeneratorConfig.from_dict``)."""
    token = _SECTION.set((where, cls))
    try:
        yield
    finally:
        _SECTION.reset(token)


# A decimal float literal (what YAML 1.1 leaves as text when the mantissa has no dot: "1e-4").
_FLOAT_RE = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")

_NONE = type(None)


@functools.lru_cache(maxsize=None)
def _field_types(cls) -> Mapping[str, Any]:
    """Field name -> resolved annotation (``from __future__ import annotations`` leaves strings).

    ``typing.get_type_hints`` resolves them all; if one does not resolve (a name its module does
    not define), each is resolved on its own in the module of the class that declares it, and one
    that still does not resolve is left unchecked (``Any``) rather than failing every config.
    """
    try:
        hints = typing.get_type_hints(cls)
    except Exception:
        hints = {}
        for klass in reversed(cls.__mro__):
            namespace = vars(sys.modules[klass.__module__]) if klass.__module__ in sys.modules else {}
            for name, ann in vars(klass).get("__annotations__", {}).items():
                try:
                    hints[name] = eval(ann, dict(namespace)) if isinstance(ann, str) else ann  # noqa: S307
                except Exception:
                    hints[name] = Any
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls)}


def describe_type(tp: Any) -> str:
    """A short human name of an annotation: ``an int``, ``a float``, ``an int or null``, ``a list of strings``..."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return "any value"
    if tp is bool:
        return "a bool (true / false)"
    if tp is int:
        return "an int"
    if tp is float:
        return "a float"
    if tp is str:
        return "a string"
    if dataclasses.is_dataclass(tp):
        return f"a mapping of {tp.__name__} fields"
    if origin is typing.Union:
        names = [describe_type(a) for a in args if a is not _NONE]
        return " or ".join(names) + (" or null" if _NONE in args else "")
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_plural(args[0])}"
        if args:
            if len(set(args)) == 1:
                return f"a list of {len(args)} {_plural(args[0])}"
            return f"a list of {len(args)} values ({', '.join(describe_type(a) for a in args)})"
        return "a list"
    if origin is list:
        return f"a list of {_plural(args[0])}" if args else "a list"
    if origin in (dict, collections.abc.Mapping) or tp in (dict, Mapping):
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def _plural(tp: Any) -> str:
    names = {int: "ints", float: "floats", str: "strings", bool: "bools (true / false)"}
    return names.get(tp) or f"items, each {describe_type(tp)}"


class _Mismatch(Exception):
    """Internal: ``value`` does not fit the annotation (turned into the ConfigError by the caller)."""


def coerce_value(value: Any, tp: Any, key: str) -> Any:
    """``value`` checked against the annotation ``tp`` (and converted where noted); ``key`` names it.

    - ``int``: an int (``True`` / ``False`` and floats such as ``2.5`` are not).
    - ``float``: a float, an int (converted), or a string that is a decimal float literal
      (``"1e-4"``, ``"-2.5E+3"``: YAML 1.1 reads a mantissa without a dot as text), converted;
      a value out of the float range is an error.
    - ``bool``: ``true`` / ``false`` only; ``str``: a string.
    - ``Optional[X]``: ``null`` or an ``X``; ``Tuple[X, ...]`` / ``Tuple[X, Y]``: a list or tuple
      (of that length), returned as a tuple of checked items; ``List[X]``: a list.
    - ``Dict`` / ``Mapping``: a mapping (returned as a dict); a config dataclass: an instance, or a
      mapping of its fields (built with :func:`config_from_dict`).
    - ``Any``: anything, unchanged.

    Raises:
        ConfigError: the value does not fit (``"<key> must be <type>, got <value> (<its type>)"``).
    """
    try:
        return _coerce(value, tp, key)
    except _Mismatch:
        hint = " (quote it to give text)" if tp is str and isinstance(value, (bool, int, float)) else ""
        raise ConfigError(f"{key} must be {describe_type(tp)}, got {value!r} ({type(value).__name__}){hint}") from None


def _coerce(value: Any, tp: Any, key: str) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any or isinstance(tp, (str, typing.TypeVar)):
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise _Mismatch
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _Mismatch
    if tp is float:
        if isinstance(value, bool):
            raise _Mismatch
        if isinstance(value, float):
            return value
        if isinstance(value, int):
            out = float(value)
        elif isinstance(value, str) and _FLOAT_RE.fullmatch(value.strip()):
            out = float(value.strip())
        else:
            raise _Mismatch
        if math.isinf(out):
            raise ConfigError(f"{key}={value!r} is out of the float range")
        return out
    if tp is str:
        if isinstance(value, str):
            return value
        raise _Mismatch
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        if isinstance(value, Mapping):
            return config_from_dict(tp, value, key)
        raise _Mismatch
    if origin is typing.Union:
        if value is None and _NONE in args:
            return None
        for option in args:
            if option is _NONE:
                continue
            try:
                return _coerce(value, option, key)
            except (_Mismatch, ConfigError):
                continue
        raise _Mismatch
    if origin in (tuple, list) or tp in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise _Mismatch
        items = list(value)
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(items) != len(args):
                raise ConfigError(f"{key} must be {describe_type(tp)}, got {len(items)}: {list(value)!r}")
            out = [coerce_value(v, t, f"{key}[{i}]") for i, (v, t) in enumerate(zip(items, args))]
        elif args:
            out = [coerce_value(v, args[0], f"{key}[{i}]") for i, v in enumerate(items)]
        else:
            out = items
        return tuple(out) if (origin is tuple or tp is tuple) else out
    if origin in (dict, collections.abc.Mapping) or tp in (dict, Mapping):
        if not isinstance(value, Mapping):
            raise _Mismatch
        if len(args) == 2:
            return {coerce_value(k, args[0], f"{key} key"): coerce_value(v, args[1], f"{key}.{k}")
                    for k, v in value.items()}
        return dict(value)
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise _Mismatch
    return value  # an annotation this checker does not know: left to the class's own checks


def config_from_dict(cls, values: Mapping[str, Any], where: Optional[str] = None):
    """Build the dataclass ``cls`` from a mapping, each value checked against its field's type.

    Args:
        cls: a dataclass type.
        values: its fields by name (missing ones take their defaults).
        where: the config section's dotted name for messages (e.g. ``"train"``); default the name
            set by :func:`config_section` for ``cls``, else the class name.

    Returns:
        ``cls(**values)`` with the values checked and converted by :func:`coerce_value` (an int
        for a float field becomes a float, a list for a tuple field a tuple, a mapping for a
        nested config dataclass that dataclass).

    Raises:
        ConfigError: a key is not a field of ``cls`` (the message lists the valid keys), a value
            does not fit its field's type (key, value and expected type are named), or ``cls``'s
            own checks (``__post_init__``) reject it; the message is kept. ``TypeError`` /
            ``KeyError`` raised by those checks come as :class:`ConfigTypeError` /
            :class:`ConfigKeyError`.
        ConfigTypeError: ``values`` is not a mapping.
    """
    if where is None:
        section = _SECTION.get()
        if section is not None and section[1] is cls:
            where = section[0]
    label = where or cls.__name__
    if not isinstance(values, Mapping):
        raise ConfigTypeError(f"{label} must be a mapping, got {type(values).__name__}")
    types = _field_types(cls)
    valid = list(types)
    unknown = sorted(set(values) - set(valid), key=str)
    if unknown:
        if where:
            raise ConfigError(f"unknown config keys {[f'{where}.{k}' for k in unknown]}; valid keys of {where}: {valid}")
        raise ConfigError(f"unknown {cls.__name__} keys {unknown}; valid keys are {valid}")
    kwargs = {name: coerce_value(value, types[name], f"{label}.{name}") for name, value in values.items()}
    try:
        return cls(**kwargs)
    except (ValueError, TypeError, KeyError) as exc:
        raise as_config_error(exc) from exc


# ----------------------------------------------------------------------------------------------
# command lines

_OVERRIDE_RE = re.compile(r"[A-Za-z_][\w-]*(?:\.[\w-]+)*=")


def is_override(token: str) -> bool:
    """Whether a command-line token is a config override ``key.subkey=value`` (a dotted key of
    letters, digits, ``_`` and ``-``, not starting with ``-``, then ``=`` and any value)."""
    return isinstance(token, str) and _OVERRIDE_RE.match(token) is not None


def split_overrides(tokens: Sequence[str]) -> Tuple[List[str], List[str]]:
    """``(overrides, others)``: the tokens that are config overrides (:func:`is_override`), in order,
    and the rest."""
    overrides = [t for t in tokens if is_override(t)]
    return overrides, [t for t in tokens if not is_override(t)]


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` for the entry points: usage mistakes are one line, and config
    overrides may stand anywhere among the options.

    - :meth:`error` raises :class:`~hogan.utils.errors.ConfigError` instead of printing the usage
      and exiting, so :func:`hogan.utils.cli.run_cli` prints one ``error: ...`` line and returns 2.
    - :meth:`add_overrides` adds the ``key=value`` arguments (``args.overrides``); then
      :meth:`parse_args` reads options and overrides in any order
      (``--config C data.num_workers=0 --no-progress train.out_dir=X``): every ``key=value`` token
      is an override, any other token that is not an option (or an option's value) is an error.
    """

    _overrides_dest: Optional[str] = None

    def error(self, message: str):
        raise ConfigError(f"{message} (see {self.prog} --help)")

    def add_overrides(self, help: str = "config overrides such as train.max_steps=100 (any position)",
                      dest: str = "overrides"):
        """Add the config overrides: every ``key=value`` token, wherever it stands, into ``args.<dest>``."""
        self._overrides_dest = dest
        return self.add_argument(dest, nargs="*", metavar="key=value", help=help)

    def parse_args(self, args=None, namespace=None):
        if self._overrides_dest is None:
            return super().parse_args(args, namespace)
        ns, extras = self.parse_known_intermixed_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        tokens = getattr(ns, self._overrides_dest) or []
        _, bad = split_overrides(tokens)
        if bad:
            self.error(f"unexpected argument {bad[0]!r}: config overrides look like key.subkey=value")
        setattr(ns, self._overrides_dest, list(tokens))
        return ns
