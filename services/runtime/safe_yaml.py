"""YAML read within limits: pipeline files, ``--config`` files, ``security:`` sections.

``yaml.safe_load`` expands aliases as it builds the document: a 593-byte "billion
laughs" (nine levels of nine aliases each) in a pipeline's ``wait_for`` becomes hundreds
of millions of list entries and hangs ``stare run``; a 100,000-deep ``[[[...`` ends in a
RecursionError traceback; ``&a [*a]`` builds a list that contains itself. `load` composes
the node graph first, counting aliases and nesting depth as it goes, then measures the
size the aliases would expand to (on the graph, without expanding it), and only then
builds the Python objects. Nothing a hand-written config needs is near the limits.
"""

from __future__ import annotations

from typing import Any

import yaml

MAX_ALIASES = 100
MAX_DEPTH = 64
MAX_NODES = 100_000  # scalars, lists and mappings once every alias is expanded
MAX_TEXT = 4 * 1024 * 1024


class YamlLimitError(ValueError):
    """A YAML document past one of the limits, or one that is not valid YAML."""


class _Loader(yaml.SafeLoader):
    def __init__(self, stream: str, source: str) -> None:
        super().__init__(stream)
        self.source = source
        self.aliases = 0
        self.depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self.aliases += 1
            if self.aliases > MAX_ALIASES:
                raise YamlLimitError(
                    f"{self.source}: more than {MAX_ALIASES} YAML aliases (*name): write "
                    "the values out, or split the file")
            return super().compose_node(parent, index)
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise YamlLimitError(f"{self.source}: nested more than {MAX_DEPTH} levels deep "
                                 f"(line {self.peek_event().start_mark.line + 1})")
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


def _expanded_size(node: yaml.Node, sizes: dict[int, int | None], source: str) -> int:
    """How many nodes ``node`` stands for with its aliases expanded; each distinct node is
    measured once (aliases share their node), so this takes time in the graph's size."""
    key = id(node)
    if key in sizes:
        size = sizes[key]
        if size is None:
            raise YamlLimitError(f"{source}: a YAML alias refers to a node that contains it "
                                 f"(line {node.start_mark.line + 1})")
        return size
    sizes[key] = None  # in progress: meeting it again below is a cycle
    size = 1
    if isinstance(node, yaml.SequenceNode):
        size += sum(_expanded_size(child, sizes, source) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        size += sum(_expanded_size(k, sizes, source) + _expanded_size(v, sizes, source)
                    for k, v in node.value)
    if size > MAX_NODES:
        raise YamlLimitError(f"{source}: its aliases expand to more than {MAX_NODES} values "
                             f"(line {node.start_mark.line + 1}): write them out or use fewer")
    sizes[key] = size
    return size


def load(text: str, source: str) -> Any:
    """The document in ``text`` (None if empty); `YamlLimitError` naming ``source`` if it
    is not valid YAML or passes a limit."""
    if len(text) > MAX_TEXT:
        raise YamlLimitError(f"{source}: {len(text)} characters, more than the limit of "
                             f"{MAX_TEXT} for a YAML settings file")
    try:
        loader = _Loader(text, source)  # checks the characters already
    except yaml.YAMLError as exc:
        raise YamlLimitError(f"{source}: not valid YAML: {exc}") from None
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node, {}, source)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise YamlLimitError(f"{source}: not valid YAML: {exc}") from None
    except RecursionError:  # aliases of nested nodes inside nested nodes, many times over
        raise YamlLimitError(f"{source}: nested too deeply once its aliases are expanded "
                             "(write the values out)") from None
    finally:
        loader.dispose()
