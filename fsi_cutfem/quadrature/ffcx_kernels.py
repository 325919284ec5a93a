"""FFCx code generation with runtime tables: the ONLY module that rewrites FFCx output.

Mechanism (DESIGN.md section 4): each runtime integral is compiled by FFCx with a *placeholder*
custom rule of ``capacity`` generic points (random interior points, random positive weights,
unique per subdomain id and capacity). In the generated C of that integral the static
``weights_*`` array and every FE table whose points axis has length ``capacity`` are replaced
by pointers into the per-cell coefficient row ``w``, after the coefficient data::

    w = [ coefficient dofs (FFCx order; point-data coefficients last) | weights[cap] |
          table_0[cap * ndofs_0] | table_1[...] | ... ]

The tables are tabulated at run time at each cell's points with FFCx's own routine
(:func:`ffcx.ir.elementtables.get_ffcx_table_values`) using the recipe (element, averaging,
derivative counts, flat component) FFCx used for that table name, recorded by wrapping
:func:`ffcx.ir.integral.build_optimized_tables` during code generation. Tables of quadrature
elements (point data) are identity tables and stay static.

Pinned to ffcx 0.11: :func:`check_kernel_shape` asserts the generated code looks as expected and
raises :class:`KernelShapeError` otherwise (tests call it on fixed forms).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import basix
import basix.ufl
import cffi
import ffcx
import ffcx.codegeneration
import ffcx.codegeneration.jit as ffcx_jit
import ffcx.compiler
import ffcx.ir.elementtables as ffcx_tables
import ffcx.ir.integral as ffcx_integral
import ffcx.options
import numpy as np
import ufl

from fsi_cutfem.logging import get_logger

__all__ = ["KernelShapeError", "TableRecipe", "RuntimeKernel", "CompiledForm", "placeholder_rule",
           "compile_form", "tabulate_extra", "check_kernel_shape", "FFCX_VERSION"]

FFCX_VERSION = "0.11"
_log = get_logger(__name__)

_CFLAGS = ["-std=c17", "-O2", "-g0"]
_REWRITE_VERSION = "rq-1"  # bump when the rewriting changes


class KernelShapeError(RuntimeError):
    """The FFCx-generated code does not have the shape this module rewrites (FFCx changed?)."""


@dataclass
class TableRecipe:
    """How to re-tabulate one FE table of a runtime kernel at run-time points."""

    name: str
    element: object
    avg: object
    derivatives: tuple
    flat_component: int
    cell: object
    ndofs: int
    key: str = ""  # hash of the table values at the placeholder points (name-independent)
    offset: int = -1  # start in the coefficient row


@dataclass
class RuntimeKernel:
    """One runtime integral: capacity, row layout and table recipes."""

    subdomain_id: int
    capacity: int
    integral_name: str
    weights_name: str
    weights_offset: int
    tables: list[TableRecipe]
    row_width: int
    static_quadrature_tables: list[str] = field(default_factory=list)


@dataclass
class CompiledForm:
    """A compiled (and rewritten) form: cffi module plus layout information."""

    module: object
    ufcx_form: object
    source: str
    coefficient_width: int
    coefficient_offsets: list[int]
    runtime: dict[int, RuntimeKernel]
    integrals: dict[tuple[int, int], tuple[int, np.ndarray, bool]]  # (type, id)->(ptr, mask, perm)


# --------------------------------------------------------------------------- placeholder rules
def placeholder_rule(cell_type: basix.CellType, subdomain_id: int, capacity: int):
    """Generic interior points and positive weights, deterministic in (cell, id, capacity)."""
    if capacity < 2:
        raise ValueError(f"capacity must be >= 2, got {capacity}")
    seed = int.from_bytes(hashlib.sha1(f"{cell_type.name}:{subdomain_id}:{capacity}".encode())
                          .digest()[:8], "little")
    rng = np.random.default_rng(seed)
    tdim = basix.topology(cell_type).__len__() - 1
    if cell_type in (basix.CellType.interval, basix.CellType.triangle,
                     basix.CellType.tetrahedron):
        bary = rng.dirichlet(np.ones(tdim + 1), size=capacity)
        bary = 0.05 / (tdim + 1) + 0.95 * bary  # keep away from the boundary
        pts = bary[:, 1:]
    else:
        pts = 0.05 + 0.9 * rng.random((capacity, tdim))
    wts = (0.5 + rng.random(capacity)) * basix.cell.volume(cell_type) / capacity
    return np.ascontiguousarray(pts), np.ascontiguousarray(wts)


# --------------------------------------------------------------------------- recipe capture
@contextlib.contextmanager
def _record_tables(rules: dict[int, np.ndarray], store: dict[int, dict[str, TableRecipe]]):
    """Wrap ffcx's build_optimized_tables to record recipes for the placeholder rules."""
    original = ffcx_integral.build_optimized_tables

    def wrapper(quadrature_rule, cell, integral_type, entity_type, modified_terminals,
                existing_tables, *args, **kwargs):
        mts = list(modified_terminals)
        res = original(quadrature_rule, cell, integral_type, entity_type, mts, existing_tables,
                       *args, **kwargs)
        pts = np.asarray(quadrature_rule.points)
        for sid, ref in rules.items():
            if integral_type == "cell" and pts.shape == ref.shape and np.array_equal(pts, ref):
                rec = store.setdefault(sid, {})
                for mt in mts:
                    tr = res.get(mt)
                    if tr is None:
                        continue
                    el = ffcx_tables.get_modified_terminal_element(mt)
                    if el is None or tr.name in rec:
                        continue
                    element, avg, derivs, fc = el
                    vals = np.ascontiguousarray(tr.values, dtype=np.float64)
                    key = hashlib.sha1(np.round(vals, 12).tobytes()
                                       + repr(vals.shape).encode()).hexdigest()
                    rec[tr.name] = TableRecipe(tr.name, element, avg, tuple(derivs), fc, cell,
                                               int(tr.values.shape[-1]), key)
        return res

    ffcx_integral.build_optimized_tables = wrapper
    try:
        yield
    finally:
        ffcx_integral.build_optimized_tables = original


def _is_quadrature_element(element, flat_component) -> bool:
    sub, _, _ = element.get_component_element(flat_component)
    return isinstance(sub, basix.ufl._QuadratureElement)


# --------------------------------------------------------------------------- code parsing
_RE_ARRAY = re.compile(
    r"static const double (?P<name>\w+)(?P<dims>(?:\[\d+\])+) = \{.*?\};\n", re.DOTALL)


def _c_list(code: str, pattern: str) -> list[str]:
    m = re.search(pattern + r"\[\d+\] = \{([^}]*)\};", code)
    if m is None:
        raise KernelShapeError(f"generated code has no array matching {pattern!r}")
    return [s.strip() for s in m.group(1).split(",") if s.strip()]


def _integral_table(code: str) -> list[tuple[int, int, str]]:
    """(integral type, subdomain id, integral name) for every integral of the single form."""
    offsets = [int(s) for s in _c_list(code, r"int form_integral_offsets_form_\w+")]
    ids = [int(s) for s in _c_list(code, r"int form_integral_ids_form_\w+")]
    names = [s.lstrip("&") for s in _c_list(code, r"static ufcx_integral\* form_integrals_form_\w+")]
    if len(ids) != len(names) or offsets[-1] != len(ids):
        raise KernelShapeError("form integral arrays of the generated code are inconsistent")
    out = []
    for itype in range(len(offsets) - 1):
        for k in range(offsets[itype], offsets[itype + 1]):
            out.append((itype, ids[k], names[k]))
    return out


def _kernel_span(code: str, integral_name: str) -> tuple[int, int]:
    start = code.find(f"void tabulate_tensor_{integral_name}(")
    end = code.find(f"// End of code for integral {integral_name}")
    if start < 0 or end < 0:
        raise KernelShapeError(f"cannot locate the kernel of integral {integral_name}")
    return start, end


def check_kernel_shape(body: str, capacity: int, coefficient_width: int) -> dict[str, list[int]]:
    """Assert the layout this module relies on; return static arrays {name: dims}.

    Checks: exactly one ``weights_*[capacity]`` array; every other static array is an FE table
    ``FE*[perm][entity][points][dofs]`` with one permutation and one entity; ``w`` is never read
    at a constant offset >= the summed coefficient element dimensions (where extra data starts).
    """
    arrays = {m.group("name"): [int(d) for d in re.findall(r"\d+", m.group("dims"))]
              for m in _RE_ARRAY.finditer(body)}
    n_static = body.count("static const double")
    if n_static != len(arrays):
        raise KernelShapeError(f"{n_static} static arrays in kernel but {len(arrays)} parsed")
    weights = [n for n in arrays if n.startswith("weights_")]
    if len(weights) != 1 or arrays[weights[0]] != [capacity]:
        raise KernelShapeError(f"expected one weights_*[{capacity}] array, found "
                               f"{ {n: arrays[n] for n in weights} }")
    for name, dims in arrays.items():
        if name in weights:
            continue
        if not name.startswith("FE") or len(dims) != 4 or dims[0] != 1 or dims[1] != 1:
            raise KernelShapeError(f"unexpected static array {name}{dims} in runtime kernel")
    consts = [int(m) for m in re.findall(r"\bw\[(\d+)", body)]
    if consts and max(consts) >= coefficient_width:
        raise KernelShapeError(f"kernel reads w[{max(consts)}] beyond the coefficient width "
                               f"{coefficient_width}: extra data would overlap coefficients")
    return arrays


def _rewrite_kernel(body: str, kernel: RuntimeKernel, recipes: dict[str, TableRecipe],
                    coefficient_width: int) -> str:
    cap = kernel.capacity
    arrays = check_kernel_shape(body, cap, coefficient_width)
    offset = coefficient_width
    kernel.weights_name = next(n for n in arrays if n.startswith("weights_"))
    kernel.weights_offset = offset
    offset += cap
    repl = {kernel.weights_name: f"const double* restrict {kernel.weights_name} = w + {offset - cap};\n"}
    swapped = []
    for name in sorted(arrays):
        dims = arrays[name]
        if name == kernel.weights_name or dims[2] != cap:
            continue
        rec = recipes.get(name)
        if rec is None:
            raise KernelShapeError(f"point-dependent table {name}{dims} has no recorded recipe")
        if _is_quadrature_element(rec.element, rec.flat_component):
            kernel.static_quadrature_tables.append(name)
            continue
        if rec.ndofs != dims[3]:
            raise KernelShapeError(f"table {name}: recipe has {rec.ndofs} dofs, code {dims[3]}")
        swapped.append(rec)
    # FFCx's table names depend on set ordering (they differ between processes), so the row
    # layout is ordered by the tables' values, which are the same on every rank and run.
    if len({r.key for r in swapped}) != len(swapped):
        raise KernelShapeError("two distinct tables have equal values at the placeholder points")
    for rec in sorted(swapped, key=lambda r: r.key):
        name, dims = rec.name, arrays[rec.name]
        rec.offset = offset
        kernel.tables.append(rec)
        repl[name] = (f"const double (*restrict {name})[1][{cap}][{dims[3]}] = "
                      f"(const double (*)[1][{cap}][{dims[3]}])(w + {offset});\n")
        offset += cap * dims[3]
    kernel.row_width = offset

    def sub(m):
        return repl.get(m.group("name"), m.group(0))

    out = _RE_ARRAY.sub(sub, body)
    for name in repl:
        if f"static const double {name}" in out:
            raise KernelShapeError(f"failed to rewrite {name}")
    return out


# --------------------------------------------------------------------------- compile + cache
def default_cache_dir() -> Path:
    return Path(os.environ.get("FSI_CUTFEM_CACHE", Path.home() / ".cache" / "fsi_cutfem")) / "quadrature"


def _build(module_name: str, source: str, decl: str, cache_dir: Path) -> None:
    """Compile with cffi into a private temp dir and move the library atomically into the cache."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=module_name, dir=cache_dir))
    try:
        builder = cffi.FFI()
        builder.set_source(module_name, source,
                           include_dirs=[ffcx.codegeneration.get_include_path()],
                           extra_compile_args=_CFLAGS)
        builder.cdef(decl)
        with contextlib.redirect_stdout(open(os.devnull, "w")):
            lib = builder.compile(tmpdir=str(tmp), verbose=False)
        os.replace(lib, cache_dir / Path(lib).name)
        (cache_dir / f"{module_name}.c").write_text(source)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _load(module_name: str, cache_dir: Path):
    finder = importlib.machinery.FileFinder(
        str(cache_dir), (importlib.machinery.ExtensionFileLoader,
                         importlib.machinery.EXTENSION_SUFFIXES))
    finder.invalidate_caches()
    spec = finder.find_spec(module_name)
    if spec is None:
        return None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def compile_form(form: ufl.Form, runtime: dict[int, tuple[np.ndarray, int]], comm,
                 cache_dir: Path | None = None) -> CompiledForm:
    """Generate, rewrite, compile (or load from cache) a form with runtime cell integrals.

    Args:
        form: UFL form whose runtime cell integrals already carry the custom placeholder rule
            (``metadata={"quadrature_rule": "custom", "quadrature_points": P, ...}``) with
            ``P = placeholder_rule(cell, id, capacity)[0]``; point-data coefficients must be the
            highest-count coefficients so that they come last in FFCx order.
        runtime: ``{subdomain_id: (placeholder points, capacity)}``.
        comm: communicator; rank 0 compiles, the others wait and load.
        cache_dir: where compiled libraries live (default ``~/.cache/fsi_cutfem/quadrature``,
            or ``$FSI_CUTFEM_CACHE/quadrature``).
    """
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    options = ffcx.options.get_options({"scalar_type": np.float64, "sum_factorization": False})
    recipes: dict[int, dict[str, TableRecipe]] = {}
    with _record_tables({sid: pts for sid, (pts, _) in runtime.items()}, recipes):
        code, _ = ffcx.compiler.compile_ufl_objects([form], options=options, namespace="fsirq")
    source = code[1]

    coeffs = form.coefficients()
    dims = [int(c.ufl_element().dim) for c in coeffs]
    offsets = [int(x) for x in np.concatenate([[0], np.cumsum(dims)])]
    width = offsets[-1]

    table = _integral_table(source)
    kernels: dict[int, RuntimeKernel] = {}
    pieces, last = [], 0
    spans = []
    for itype, sid, name in table:
        if itype == 0 and sid in runtime:
            spans.append((_kernel_span(source, name), sid, name))
    missing = set(runtime) - {sid for _, sid, _ in spans}
    if missing:
        raise KernelShapeError(f"no cell integral generated for runtime ids {sorted(missing)}")
    for (s, e), sid, name in sorted(spans):
        k = RuntimeKernel(sid, runtime[sid][1], name, "", -1, [], -1)
        body = _rewrite_kernel(source[s:e], k, recipes.get(sid, {}), width)
        pieces += [source[last:s], body]
        last = e
        kernels[sid] = k
    pieces.append(source[last:])
    source = "".join(pieces)

    # Cache key: the UFL signature (deterministic, includes the placeholder rules), the
    # capacities and the toolchain. The generated text itself is not deterministic (FFCx emits
    # set-ordered statements), so rank 0's source is the one compiled, and every rank checks
    # that its own table layout equals the layout stored beside the library.
    layout = json.dumps({str(k): [v.weights_offset, v.row_width,
                                  [(t.key, t.offset, t.ndofs) for t in v.tables]]
                         for k, v in sorted(kernels.items())}, sort_keys=True)
    key = "|".join([form.signature(), repr(sorted((k, c) for k, (_, c) in runtime.items())),
                    ffcx.__version__, cffi.__version__, repr(_CFLAGS), _REWRITE_VERSION])
    module_name = "fsirq_" + hashlib.sha256(key.encode()).hexdigest()[:32]
    decl = (ffcx_jit.UFC_HEADER_DECL.format("float64") + ffcx_jit.UFC_INTEGRAL_DECL
            + ffcx_jit.UFC_FORM_DECL + "extern ufcx_form* form_fsirq_0;\n")
    sidecar = cache_dir / f"{module_name}.layout.json"
    error = None
    if comm.rank == 0:
        try:
            cached = sidecar.exists() and sidecar.read_text() == layout
            if not cached or _load(module_name, cache_dir) is None:
                _log.info("compiling runtime-quadrature kernels %s", module_name)
                _build(module_name, source, decl, cache_dir)
                tmp = sidecar.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text(layout)
                os.replace(tmp, sidecar)
        except Exception as e:  # noqa: BLE001  (re-raised on every rank below)
            error = e
    error = comm.bcast(None if error is None else repr(error), root=0)
    if error is not None:
        raise RuntimeError(f"runtime-kernel compilation failed on rank 0: {error}")
    if sidecar.read_text() != layout:
        raise KernelShapeError(f"rank {comm.rank}: table layout differs from the compiled one")
    mod = _load(module_name, cache_dir)
    if mod is None:
        raise RuntimeError(f"compiled module {module_name} not found in {cache_dir}")

    ufcx_form = mod.lib.form_fsirq_0
    if ufcx_form.num_coefficients != len(coeffs):
        raise KernelShapeError(f"ufcx form has {ufcx_form.num_coefficients} coefficients, "
                               f"UFL form {len(coeffs)}")
    if list(ufcx_form.original_coefficient_positions[0:len(coeffs)]) != list(range(len(coeffs))):
        raise KernelShapeError("FFCx coefficient order differs from form.coefficients() order")
    integrals = {}
    ffi = mod.ffi
    for k, (itype, sid, name) in enumerate(table):
        integ = ufcx_form.form_integrals[k]
        mask = np.array([integ.enabled_coefficients[i] for i in range(len(coeffs))], dtype=np.int8)
        ptr = int(ffi.cast("uintptr_t", integ.tabulate_tensor_float64))
        integrals[(itype, sid)] = (ptr, mask, bool(integ.needs_facet_permutations))
    return CompiledForm(mod, ufcx_form, source, width, offsets, kernels, integrals)


# --------------------------------------------------------------------------- runtime tables
def tabulate_extra(kernel: RuntimeKernel, points: np.ndarray, weights: np.ndarray,
                   out: np.ndarray) -> None:
    """Fill the extra block (weights, tables) of rows ``out`` for ``points[nc, cap, tdim]``.

    Vectorised: each table is tabulated once at all ``nc * cap`` points.
    """
    nc, cap, tdim = points.shape
    assert cap == kernel.capacity and weights.shape == (nc, cap)
    out[:, kernel.weights_offset:kernel.weights_offset + cap] = weights
    flat = points.reshape(-1, tdim)
    for t in kernel.tables:
        if nc == 0:
            continue
        vals = ffcx_tables.get_ffcx_table_values(flat, t.cell, "cell", t.element, t.avg, "cell",
                                                 t.derivatives, t.flat_component, 0)["array"]
        if vals.shape != (1, 1, nc * cap, t.ndofs):
            raise KernelShapeError(f"table {t.name}: tabulated shape {vals.shape}")
        out[:, t.offset:t.offset + cap * t.ndofs] = vals.reshape(nc, cap * t.ndofs)
