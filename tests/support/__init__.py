"""Test-only helpers (not part of the package).

``tests/`` is on ``sys.path`` when pytest runs (rootdir conftest, prepend import
mode), so these modules import as ``support.<name>``; spawned pool workers inherit
that path, and Ray actors get it through ``RayBackend(..., sys_path=[...])``.
"""
