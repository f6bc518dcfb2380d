"""The mark of the tests that need a local copy of Drake's ``drake_models`` package (the YCB
objects, the real iiwa and WSG: ../shared/data/drake_models); a clean clone skips them."""

from __future__ import annotations

import pytest

from station.sim.object_sets import LOCAL_DRAKE_MODELS

needs_ycb = pytest.mark.skipif(not (LOCAL_DRAKE_MODELS / "ycb").is_dir(),
                               reason="no local drake_models package")
