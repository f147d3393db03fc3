"""Demonstration repository: episode files, SQLite catalog, recorder, exports and the training dataset.

Public API: :class:`Repository`, :class:`Step`, :class:`EpisodeWriter`, :class:`Episode`,
:class:`EpisodeRow`, :class:`CheckReport`; the torch dataset is in :mod:`teleskill.data.dataset`
(imported on demand, it needs torch).
"""

from teleskill.data.catalog import EpisodeRow
from teleskill.data.episode_file import Episode, EpisodeInfo
from teleskill.data.recorder import Cadence, EpisodeWriter
from teleskill.data.repository import CheckReport, ReindexReport, Repository
from teleskill.data.schema import ACTORS, CLIP_AXES, SCHEMA_VERSION, SOURCES, Step

__all__ = [
    "ACTORS", "CLIP_AXES", "SCHEMA_VERSION", "SOURCES", "Cadence", "CheckReport", "Episode", "EpisodeInfo",
    "EpisodeRow", "EpisodeWriter", "ReindexReport", "Repository", "Step",
]
