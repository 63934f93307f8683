"""The bottom layer: argument checks, typed config loading, atomic file I/O, lazy exports.

Numpy only.
"""

from dsrl_drake.core.checks import as_float_array, as_generator, check_int, check_positive
from dsrl_drake.core.config import (
    ConfigError,
    TaggedUnion,
    dump_yaml,
    from_dict,
    load_yaml,
    parse_yaml,
    to_dict,
)
from dsrl_drake.core.io import (
    atomic_open,
    jsonable,
    load_npz,
    marked_span,
    write_bytes,
    write_csv,
    write_json,
    write_npz,
    write_text,
    write_with,
)
from dsrl_drake.core.lazy import check_import_path, import_object, lazy_exports

__all__ = ["ConfigError", "TaggedUnion", "as_float_array", "as_generator", "atomic_open",
           "check_import_path", "check_int", "check_positive", "dump_yaml", "from_dict",
           "import_object", "jsonable", "lazy_exports", "marked_span",
           "load_npz", "load_yaml", "parse_yaml", "to_dict", "write_bytes", "write_csv",
           "write_json", "write_npz", "write_text", "write_with"]
