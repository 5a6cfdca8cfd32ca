"""Fixed bodies that overlap: the cell's world obstacles, scene objects and bin, checked pairwise before any plan.

A body is a named fixed object: an obstacle, a scene object (its shapes together), the bin (floor and walls
together). Two bodies deeper into each other than :data:`OVERLAP_TOL` make the cell an error naming both — a bin
sunk into its table plans a different cell than the one described — unless the cell declares their contact
(``bin.rests_on``, an obstacle's ``touches``: parts joined into one, one object standing in another), which is
then accepted. Depth is coal's signed distance for primitives (boxes, cylinders, spheres, planes); a mesh's
distance is unsigned, so a mesh pair overlaps when coal's collision query says the triangles intersect.
"""

from __future__ import annotations

from .. import BinpickError

OVERLAP_TOL = 1e-3  # m: bodies resting on each other touch (signed distance ~0); deeper is an overlap


def signed_distance(geom_a, pose_a, geom_b, pose_b) -> float:
    """Signed distance [m] between two coal geometries at their world poses (pin.SE3): negative when they
    penetrate. A mesh's distance is unsigned: where its triangles intersect the other body, the deepest
    penetration of coal's contacts (a body wholly inside a closed mesh touches no triangle: it is not seen)."""
    import coal
    ta = coal.Transform3s(pose_a.rotation, pose_a.translation)
    tb = coal.Transform3s(pose_b.rotation, pose_b.translation)
    d = float(coal.distance(geom_a, ta, geom_b, tb, coal.DistanceRequest(), coal.DistanceResult()))
    if isinstance(geom_a, coal.BVHModelBase) or isinstance(geom_b, coal.BVHModelBase):
        res = coal.CollisionResult()
        if coal.collide(geom_a, ta, geom_b, tb, coal.CollisionRequest(coal.CollisionRequestFlag.CONTACT, 256), res):
            return min(0.0, min(float(c.penetration_depth) for c in res.getContacts()))
        return max(d, 0.0)
    return d


def declared_contacts(spec) -> set:
    """Pairs of body names whose contact the cell declares (``bin.rests_on``, obstacles' ``touches``)."""
    out = set()
    if spec.bin.enabled and spec.bin.rests_on is not None:
        out.add(frozenset(("bin", spec.bin.rests_on)))
    for s in spec.obstacles:
        out.update(frozenset((s.name, other)) for other in s.touches)
    return out


def check_fixed_overlaps(bodies, spec, tol: float = OVERLAP_TOL) -> None:
    """``bodies``: (body name, geometry, world pose) of every fixed shape of the cell (several shapes may share a
    body). Raises the first undeclared overlap deeper than ``tol``, one line naming both bodies."""
    declared = declared_contacts(spec)
    names = {b for b, _, _ in bodies}
    for pair in declared:
        unknown = sorted(pair - names)
        if unknown:
            raise BinpickError(f"cell: a declared contact names {unknown[0]!r}, which is no fixed body of the cell; "
                               f"bodies are {sorted(names)}")
    for i, (a, ga, pa) in enumerate(bodies):
        for b, gb, pb in bodies[i + 1:]:
            if a == b or frozenset((a, b)) in declared:
                continue
            d = signed_distance(ga, pa, gb, pb)
            if d < -tol:
                if b == "bin":  # "bin and table": the body that was placed first
                    a, b = b, a
                depth = f"by {-d * 1000:.1f} mm"
                hint = f"bin.rests_on: {b}" if a == "bin" else f"touches: [{b}] on obstacle {a}"
                raise BinpickError(f"cell: {a} and {b} overlap ({depth}; tolerance {tol * 1000:g} mm): move one, "
                                   f"or declare the contact ({hint})")
