"""Which repertoire a grasp uses: the one trained with the object on the face it rests on now.

A repertoire covers one stable face (``objects.faces``): trajectories recorded with a mug standing do not grasp it
lying on its side. The perceived pose tells the face (``face_of``: the support normal closest to world -z).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from qdgrasp.objects.faces import face_of
from qdgrasp.skills.grasp.repertoire import NoFaceRepertoire, Repertoire, RepertoireError, mission_repertoire
from qdgrasp.skills.tree import Failure

if TYPE_CHECKING:
    from qdgrasp.skills.context import SkillContext


def repertoire_for_pose(ctx: SkillContext, rep: Repertoire, T_W_O: np.ndarray, can_switch: bool = True) -> Repertoire:
    """``rep`` when the object at ``T_W_O`` rests on the face ``rep`` covers, else the platform's repertoire for
    that face (loaded once per mission). Failure ``no_face_repertoire`` when there is none, or when the caller cannot
    hand another repertoire on (``can_switch``: Adapt's ``face_repertoire`` output is bound)."""
    face = face_of(rep.object, T_W_O)
    if face == rep.face:
        return rep
    if not can_switch:
        raise Failure(
            "no_face_repertoire",
            f"{rep.object} rests on its face {face}, the repertoire covers face {rep.face}: bind Adapt's "
            "face_repertoire output to the repertoire key so the face's repertoire reaches Filter and Plan",
        )
    try:
        return mission_repertoire(ctx, rep.object, face)
    except NoFaceRepertoire as exc:
        raise Failure("no_face_repertoire", str(exc)) from None
    except RepertoireError as exc:
        raise Failure("no_repertoire", str(exc)) from None
