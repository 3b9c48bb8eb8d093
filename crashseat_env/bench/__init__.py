"""Speed and soak benchmarks behind ``crashseat bench`` and ``crashseat soak``.

This subpackage owns the measurements whose latest figures go into docs/BENCHMARKS.md (:mod:`.simulator`,
:mod:`.environment`) and the soak section of docs/RELIABILITY.md (:mod:`.soak`).  It ships with the package,
so the commands work after an install; they write the project's documents only in a source checkout or into
a folder they are given (:func:`crashseat_env.common.io.docs_folder`).
"""
