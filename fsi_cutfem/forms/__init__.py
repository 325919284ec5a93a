"""Pure-UFL weak forms (no dolfinx imports).

Every module in this subpackage imports only ``ufl`` and ``basix.ufl`` so the forms can be
built and checked at form level without a mesh. ``tests/test_layering.py`` enforces that.
"""
