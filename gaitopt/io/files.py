"""Small file helpers shared by the readers and writers (atomic writes, path checks): :mod:`gaitopt._files`."""

from gaitopt._files import atomic_output, atomic_write_text, check_output_folder, check_readable, jsonable, output_folder

__all__ = ["atomic_output", "atomic_write_text", "check_readable", "check_output_folder", "output_folder", "jsonable"]
