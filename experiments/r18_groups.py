"""DOF groups for the partitioned searches: the maximal unbranched chains of a scene's kinematic tree.

A chain starts at a body with DOFs whose nearest ancestor with DOFs has DOFs on more than one child chain (a
branching point), or at the root, and follows single children down: the body's root, trunk, head, each arm,
each leg; the hand's root and each finger. The optimisers take these as ``groups`` (lists of DOF names),
since the ask/tell :class:`~optimizers.base.Problem` carries levels and names but no tree (see the report).
"""

from __future__ import annotations

import numpy as np


def limb_groups(scene) -> list[list[str]]:
    """Chains of DOF names, root first, in the pose space's DOF order within each chain."""
    m, space = scene.model, scene.pose_space
    body_of_dof = m.jnt_bodyid[space.joint_of_dof]
    has_dofs = set(int(b) for b in body_of_dof)

    def dof_parent(b: int) -> int:
        """The nearest proper ancestor of body b that has DOFs (0 = world when none)."""
        p = int(m.body_parentid[b])
        while p != 0 and p not in has_dofs:
            p = int(m.body_parentid[p])
        return p

    children: dict[int, list[int]] = {}
    for b in sorted(has_dofs):
        children.setdefault(dof_parent(b), []).append(b)
    head_of: dict[int, int] = {}
    for b in sorted(has_dofs):  # parents come before children in MuJoCo's body order
        p = dof_parent(b)
        head_of[b] = head_of[p] if p in has_dofs and len(children.get(p, [])) == 1 else b
    order: list[int] = []
    for b in sorted(has_dofs):
        if head_of[b] not in order:
            order.append(head_of[b])
    groups = [[space.names[i] for i in np.flatnonzero([head_of[int(bb)] == h for bb in body_of_dof])]
              for h in order]
    return groups


if __name__ == "__main__":
    import silenv

    for name in ("body", "hand"):
        print(name, limb_groups(silenv.load_scene(name, cameras=1)))
