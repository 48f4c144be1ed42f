"""C export of the controller: the whole control step as a self-contained C library (``toolbox export``).

* :mod:`toolbox.export.codegen`: generation (CasADi code generator + C templates);
* :mod:`toolbox.export.cabi`: the C structs, described once (header and ctypes);
* :mod:`toolbox.export.verify`: the C step against the Python controller on recorded states.
"""

from toolbox.export.codegen import (
    DEFAULT_PREFIX,
    ExportResult,
    PreparedExport,
    export_controller,
    prepare_export,
    write_export,
)

__all__ = [
    "DEFAULT_PREFIX",
    "ExportResult",
    "PreparedExport",
    "export_controller",
    "prepare_export",
    "write_export",
]
