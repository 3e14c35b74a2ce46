"""Reading the YAML files people write (alignments, configs, sweep specs): PyYAML's safe
loader, except that a mapping that names a key twice is refused. PyYAML keeps the last value
and says nothing, so a file with a task's ID, or a ``train:`` section, given twice would be
read as something its author did not write."""

from __future__ import annotations

from functools import cache
from typing import Any

from salctl.errors import SalctlError

MERGE_TAG = "tag:yaml.org,2002:merge"


class DuplicateKey(Exception):
    """A mapping names ``key`` at ``first`` and again at ``again`` (1-based lines)."""

    def __init__(self, key: Any, first: int, again: int):
        super().__init__(key, first, again)
        self.key, self.first, self.again = key, first, again


@cache
def _loader() -> type:
    import yaml

    class UniqueKeyLoader(yaml.SafeLoader):
        """`yaml.SafeLoader` that raises `DuplicateKey` for a key given twice in one mapping
        (merged ``<<:`` keys may be overridden, as YAML means them to be)."""

        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                seen: dict[Any, int] = {}
                for key_node, _ in node.value:
                    if key_node.tag == MERGE_TAG:
                        continue
                    key = self.construct_object(key_node, deep=True)
                    try:
                        first = seen.get(key)
                    except TypeError:  # an unhashable key: the base class says so
                        continue
                    line = key_node.start_mark.line + 1
                    if first is not None:
                        raise DuplicateKey(key, first, line)
                    seen[key] = line
            return super().construct_mapping(node, deep)

    return UniqueKeyLoader


def safe_load(text: str, source: str) -> Any:
    """``yaml.safe_load(text)``, refusing a mapping with a key twice by one line that names
    ``source`` (the file), the key and its lines. Other YAML errors propagate as
    `yaml.YAMLError`, for the caller to word."""
    import yaml

    try:
        return yaml.load(text, Loader=_loader())  # noqa: S506 (a SafeLoader subclass)
    except DuplicateKey as e:
        where = f"line {e.first}" if e.first == e.again else f"lines {e.first} and {e.again}"
        raise SalctlError(f"{source}: key {e.key!r} is given twice ({where}); each key of a "
                          "mapping may be given once") from None
