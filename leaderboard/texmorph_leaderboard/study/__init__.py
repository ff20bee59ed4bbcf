"""The user-study kit: ``texmorph study`` writes a static two-alternative forced-choice study of
the runs' morphs, ``texmorph study-score`` turns its answers into Bradley-Terry scores per method
and criterion (docs/study.md).

A study is a folder of plain files (``index.html``, ``study.js``, ``study-data.js``, the
animations): a participant opens ``index.html`` (from the file system or any static host), types
an id, and judges trials: two morphs of the same pair side by side, one question per criterion
("which keeps the structure better?"), left or right. Their id seeds the order of the trials
and which side each morph is on; a share of the trials comes back later with the sides swapped
(consistency), and attention checks pit a morph against its own frozen copy (its first frame,
held: no morph at all, so an attentive participant never prefers it). At the end the answers
download as a JSON file; nothing is sent anywhere.

Scoring (:func:`score_answers`) checks every answers file against ``study.json`` (its sha256,
every trial, side and criterion), leaves out the participants who failed more attention checks
than allowed, fits a Bradley-Terry model per criterion to the first presentations (Hunter's MM
algorithm), bootstraps participants for 95 % intervals, and measures agreement between
participants (Fleiss' kappa per criterion) and within them (the repeated trials).
:func:`join_user_scores` puts the scores into the leaderboard as ``user_<criterion>`` columns.
"""

from __future__ import annotations

from ..tables.rows import join_user_scores
from .build import build_study
from .common import ANSWERS_FORMAT, CRITERIA, RESULTS_FORMAT, STUDY_FORMAT
from .scores import bradley_terry, fleiss_kappa, format_scores, load_study_results, score_answers, write_study_results

__all__ = [
    "build_study",
    "score_answers",
    "join_user_scores",
    "load_study_results",
    "write_study_results",
    "format_scores",
    "bradley_terry",
    "fleiss_kappa",
    "CRITERIA",
    "STUDY_FORMAT",
    "ANSWERS_FORMAT",
    "RESULTS_FORMAT",
]
