"""Referee (package ``services.referee``; sim only): scores the match from ground truth.

Inputs: ``pickbus/<cell>/sim/truth`` (the only service besides tests allowed to read it) and the
bus clock. Outputs: ``pickbus/<cell>/referee/score`` (MatchScore, 1 Hz sim time, then the final
score, latched), ``pickbus/<cell>/referee/events`` (MatchEvent: stacked, removed, toppled, final).
Rules (``../shared/challenge.md``): points = value x altitude (mm of the block centre above the goal
platform top), static 10, dynamic 20, for blocks resting on the goal platform or on blocks on it,
counted at the end of the match. Only released blocks count: a block that touches any part of a
robot at the final time (the sim's MuJoCo contacts, ``BlockTruth.touching``) is excluded and listed
in the final score's ``TeamScore.excluded`` with the reason (an ``excluded`` event too).
"""

from services.referee.scoring import StackedBlock, score_stack

__all__ = ["StackedBlock", "score_stack"]
