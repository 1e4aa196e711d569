#!/usr/bin/env python3
"""Reference solutions for tests/fem_cli.rs with scikit-fem (27-node quadratic hexahedra, linear
elasticity): the same problems, measured the same way, one number printed.

    python3 tests/fem_skfem.py cantilever   # tip deflection, m (mean over the tip face's corners)
    python3 tests/fem_skfem.py compression  # shortening of the block, m (mean over the top face)
    python3 tests/fem_skfem.py torsion      # twist per length between x = -0.2 L and 0.2 L, rad/m

Exits with status 3 (and a line on stderr) when numpy, scipy or scikit-fem is missing, so that
the Rust test can skip. Keep the geometry, loads and material in step with tests/fem_cli.rs.
"""
import sys

try:
    import numpy as np
    from skfem import (BilinearForm, Basis, ElementHex2, ElementVector, FacetBasis,
                       LinearForm, MeshHex, asm, condense, solve)
    from skfem.helpers import ddot, div, dot, sym_grad
except ImportError as e:  # pragma: no cover
    print(f"scikit-fem is not available ({e})", file=sys.stderr)
    sys.exit(3)

E, NU = 1.0e5, 0.3
G = E / (2.0 * (1.0 + NU))
LAMBDA = E * NU / ((1.0 + NU) * (1.0 - 2.0 * NU))


@BilinearForm
def elasticity(u, v, w):
    # 2 mu eps(u) : eps(v) + lambda div u div v (skfem.models.elasticity builds the whole
    # 3x3x3x3 operator per pair of basis functions: ten times slower)
    return 2.0 * G * ddot(sym_grad(u), sym_grad(v)) + LAMBDA * div(u) * div(v)


def model(size, cells):
    """Mesh of the box [-s/2, s/2]^3 and the stiffness matrix."""
    axes = [np.linspace(-s / 2.0, s / 2.0, n + 1) for s, n in zip(size, cells)]
    m = MeshHex.init_tensor(*axes)
    # 3x3x3 Gauss points integrate the Q2 stiffness exactly on boxes (the default takes 7x7x7).
    basis = Basis(m, ElementVector(ElementHex2()), intorder=4)
    k = asm(elasticity, basis)
    return m, basis, k


def traction(m, on_face, t):
    """Load vector of the traction t(x) (a function of the facet points, shape (3, ...)) on the
    facets where on_face(x) holds."""
    fb = FacetBasis(m, ElementVector(ElementHex2()), facets=m.facets_satisfying(on_face),
                    intorder=4)

    @LinearForm
    def form(v, w):
        return dot(t(w.x), v)

    return asm(form, fb)


def vertex_values(m, basis, u, select):
    """Displacements (3, n) at the mesh vertices where select(p) holds."""
    idx = np.nonzero(select(m.p))[0]
    return u[basis.nodal_dofs[:, idx]], m.p[:, idx]


def cantilever():
    length, b = 0.1, 0.01
    i = b ** 4 / 12.0
    f = 0.01 * length * 3.0 * E * i / length ** 3
    m, basis, k = model([length, b, b], [20, 4, 4])
    load = traction(m, lambda x: np.isclose(x[0], length / 2.0),
                    lambda x: np.array([0.0 * x[0], 0.0 * x[0], -f / b ** 2 + 0.0 * x[0]]))
    clamp = basis.get_dofs(lambda x: np.isclose(x[0], -length / 2.0)).all()
    u = solve(*condense(k, load, D=clamp))
    corner = lambda p: np.isclose(p[0], length / 2.0) & np.isclose(abs(p[1]), b / 2.0) \
        & np.isclose(abs(p[2]), b / 2.0)
    v, _ = vertex_values(m, basis, u, corner)
    return -v[2].mean()


def compression():
    a, h = 0.02, 0.04
    f = 0.01 * E * a * a
    m, basis, k = model([a, a, h], [4, 4, 8])
    load = traction(m, lambda x: np.isclose(x[2], h / 2.0),
                    lambda x: np.array([0.0 * x[0], 0.0 * x[0], -f / a ** 2 + 0.0 * x[0]]))
    held = np.concatenate([
        basis.get_dofs(lambda x: np.isclose(x[0], -a / 2.0)).all("u^1"),
        basis.get_dofs(lambda x: np.isclose(x[1], -a / 2.0)).all("u^2"),
        basis.get_dofs(lambda x: np.isclose(x[2], -h / 2.0)).all("u^3"),
    ])
    u = solve(*condense(k, load, D=np.unique(held)))
    v, _ = vertex_values(m, basis, u, lambda p: np.isclose(p[2], h / 2.0))
    return -v[2].mean()


def torsion():
    length, a = 0.1, 0.01
    j = 0.1406 * a ** 4
    t = 0.01 * G * j / length
    p = 2.0 * t / a  # total force on each half of the end face
    m, basis, k = model([length, a, a], [20, 4, 4])
    load = traction(m, lambda x: np.isclose(x[0], length / 2.0),
                    lambda x: np.array([0.0 * x[0], 0.0 * x[0],
                                        np.sign(x[1]) * p / (a * a / 2.0)]))
    clamp = basis.get_dofs(lambda x: np.isclose(x[0], -length / 2.0)).all()
    u = solve(*condense(k, load, D=clamp))

    def twist(x):
        corner = lambda q: np.isclose(q[0], x) & np.isclose(abs(q[1]), a / 2.0) \
            & np.isclose(abs(q[2]), a / 2.0)
        v, r = vertex_values(m, basis, u, corner)
        r, q = r[1:], r[1:] + v[1:]
        r = r - r.mean(axis=1, keepdims=True)
        q = q - q.mean(axis=1, keepdims=True)
        return np.mean(np.arctan2(r[0] * q[1] - r[1] * q[0], r[0] * q[0] + r[1] * q[1]))

    return (twist(0.2 * length) - twist(-0.2 * length)) / (0.4 * length)


if __name__ == "__main__":
    problems = {"cantilever": cantilever, "compression": compression, "torsion": torsion}
    if len(sys.argv) != 2 or sys.argv[1] not in problems:
        print(f"usage: {sys.argv[0]} {'|'.join(problems)}", file=sys.stderr)
        sys.exit(2)
    print(f"{problems[sys.argv[1]]():.9e}")
