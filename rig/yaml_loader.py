"""The YAML loader of rig's config files: PyYAML's safe loader with numbers as a lab
writes them (`NumberLoader`). Kept apart from `rig.configuration` so that a command
that never reads YAML (its ``--help``, a fit of a CSV recording) does not import PyYAML.

Failure modes: PyYAML's (`yaml.YAMLError`), turned into one `ConfigError` line by
`rig.configuration.load_yaml`.
"""

from __future__ import annotations

import re

import yaml

from rig.numbers import SuspectNumber


class NumberLoader(yaml.SafeLoader):
    """PyYAML's safe loader with numbers as a lab writes them (`parse_number`'s rule):
    ``1e3``, ``2.5E-4`` and ``-1e9`` are numbers (YAML 1.1 wants a dot and a signed
    exponent, so PyYAML reads them as text; YAML 1.2 and every lab user read them as
    numbers), ``017`` is 17 (not YAML 1.1's octal 15), and what YAML 1.1 alone reads as a
    number (``1_0`` as 10, ``0x10``, ``0b11``, ``1:30`` as 90) is a `SuspectNumber`: text
    that a number field refuses, naming the key. Integers stay integers, quoted text
    stays text, ``.inf``/``.nan`` are floats (the range checks refuse them). A key given
    twice in one mapping is an error (PyYAML keeps the last silently: the first of two
    ``max_velocity_m_s`` lines would be ignored)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _value in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":  # "<<: *anchor" merges; its keys may be overridden
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:  # an unhashable key: PyYAML's own error follows
                    continue
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"the key {key!r} is given twice (first on line {first.start_mark.line + 1})", key_node.start_mark
                    )
        return super().construct_mapping(node, deep=deep)


_INT_TAG, _FLOAT_TAG, _SUSPECT_TAG = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float", "tag:rig:suspect-number"
_YAML_11_NUMBERS = [
    regexp for resolvers in yaml.SafeLoader.yaml_implicit_resolvers.values() for tag, regexp in resolvers
    if tag in (_INT_TAG, _FLOAT_TAG)
]
NumberLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in (_INT_TAG, _FLOAT_TAG)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
NumberLoader.add_implicit_resolver(_INT_TAG, re.compile(r"^[-+]?[0-9]+$"), list("-+0123456789"))
NumberLoader.add_implicit_resolver(
    _FLOAT_TAG,
    re.compile(r"^(?:[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."),
)
for _regexp in dict.fromkeys(_YAML_11_NUMBERS):  # after ours: what only YAML 1.1 calls a number
    NumberLoader.add_implicit_resolver(_SUSPECT_TAG, _regexp, list("-+0123456789."))
NumberLoader.add_constructor(_INT_TAG, lambda loader, node: int(loader.construct_scalar(node)))
NumberLoader.add_constructor(_SUSPECT_TAG, lambda loader, node: SuspectNumber(loader.construct_scalar(node)))
