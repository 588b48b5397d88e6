"""Export a tuned controller to the drive: dependency-free C99, compiled back in the loop (``CController``).

See docs/export.md. :func:`export_c` writes the C of a built controller from the same law
definitions the compiled kernels run (:mod:`._translate` reads their Python source);
:data:`EXPORTABLE` is the allow-list of controller names, :data:`NOT_EXPORTABLE` says why the
others are refused.
"""
from .c99 import EXPORTABLE, NOT_EXPORTABLE, CExport, check_exportable, export_c, write_export
from .ccontroller import CFLAGS, CController, compile_export

__all__ = ["EXPORTABLE", "NOT_EXPORTABLE", "CExport", "check_exportable", "export_c", "write_export", "CFLAGS",
           "CController", "compile_export"]
