"""What the CLI (``contextnav``) and the benchmarks (``bench``) share, below both of them.

``contextnav`` imports ``bench`` (its ``bench`` command) and ``stack``; ``bench`` imports ``stack`` and never
``contextnav``. Here: the local process stack (:mod:`stack.launcher`) and the one user-facing error
(:mod:`stack.errors`).
"""
