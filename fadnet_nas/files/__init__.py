"""Reading and writing the toolkit's files: atomic writes, YAML with one-line errors, one schema checker."""

from .atomic import atomic_open, atomic_save, atomic_write_text, remove_stale_temps
from .schema import Fields
from .yamlio import read_yaml

__all__ = ["Fields", "atomic_open", "atomic_save", "atomic_write_text", "read_yaml", "remove_stale_temps"]
