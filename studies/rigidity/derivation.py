"""The derivation on docs/RIGIDITY.md: what the law and its stability argument become for a
rigid graph with redundant edges (DESIGN.md §1; checked in tests/formation/test_rigid.py).

Text only, inserted by :mod:`studies.rigidity.page` as it stands.
"""

__all__ = ["DERIVATION"]

DERIVATION = """\
### What changes for a graph with redundant edges

Nothing in the law's form. With `m >= 2n - 3` edges (rank `2n - 3`):

* `s*(z) = (r^T R R^T Sbar) / (Sbar^T R R^T Sbar)` and `V = |r - s* Sbar|^2` are defined for
  any edge set. `s_D = |R^T Sbar|^2 > 0` holds for every graph, with no assumption: `R z = 2r`
  (`r` is quadratic in `z`), so `z . (R^T Sbar) = 2 r . Sbar > 0` - a positive vector is
  never a self-stress.
* `R R^T Sbar = (D_hat r_hat)[:m]` rests on the cosine law for two edges that share a vertex,
  `(R R^T)_kl = r_k + r_l - r_g`, whichever graph the third side `g` lies in. With more edges
  more triangles close inside `G` (their `g` is a column of a `G`-edge); in `K_n` all do and
  `G'` is empty. So `D_hat`, the weights `w = M_hat^T (r - s* Sbar)` (one per edge of
  `G_tri = G^2`) and `u = -R_hat^T w = -(s_D^2/2) grad V` are the minimal case's formulas
  with `m` rows. What changes is their size: an extra edge between agents at hop distance 2
  takes that pair out of `G'`; one between agents further apart can bring new 2-hop pairs in.
  Each agent still needs the global `w` and its 1- and 2-hop neighbours' positions.
* The shape must be *consistent*: a minimally rigid graph's length map has full rank `m`, so
  every `Sbar` near a realisable one is realisable; with `m - (2n - 3)` redundant edges the
  realisable `r` form a `(2n - 3)`-dimensional set in `R^m`, and `Sbar` must meet that many
  more conditions. `formation.rigid.check_consistent_shape` realises the lengths
  (trilateration with backtracking over mirror choices, then least squares) and refuses with
  the residual otherwise; shapes given as points are consistent by construction.

Checked in `tests/formation/test_rigid.py`: the law against finite differences of `V` and
against the literal `M_hat` on random rigid graphs (Henneberg plus 1-4 edges, and `K_n`), the
`D_hat` identity, `z . R^T Sbar = 2 r . Sbar`, bit-identical per-agent velocities, and the
Hessian below.

### What of the paper's stability argument still holds

* **Holds, for any graph:** the law is a gradient flow, `dV/dt = -(k/2) |grad V|^2 <= 0`
  (unsaturated), and `V = 0` exactly when `r` is proportional to `Sbar`.
* **Holds, and is sharper than the paper's local claim:** at a desired configuration that is
  infinitesimally rigid, the Hessian of `V` is `2 J^T J` with `J = dd/dz`, whose kernel is
  exactly the 4 similarity directions (2 translations, rotation, scale): the set of similar
  geometries is a Morse-Bott minimum, hence locally exponentially stable - for minimal and
  redundant graphs alike. The test finds exactly 4 zero eigenvalues for n = 5, 6, 8 with 2
  redundant edges.
* **Lost:** the paper's step "`rank R_hat^T M_hat^T = 2n - 3`, so `grad V = 0` only on the
  shape" needs `m = 2n - 3`. With redundancy `R^T` has a kernel, the self-stresses (dimension
  `m - (2n - 3)` at a generic `z`), so critical points with `d = r - s* Sbar != 0` are not
  excluded, and `L = |R^T d|^2` - the DOS and `J`'s integrand - can vanish off the shape.
  The exponential bound through the smallest eigenvalue of `R M M^T R^T` (an `m x m` matrix
  of rank at most `2n - 3`) is 0 and proves nothing; near the shape `d` lies in the range of
  `R` to first order, which is where the Morse-Bott argument takes over. Which starts reach
  the shape is therefore only observed, below; `shape_error` (`|r - s Sbar| / |r|`), not `L`,
  certifies convergence.
"""
