import pytest
from analysis_synth import sine_motion

from rig.analysis.models import Motion


@pytest.fixture
def motion() -> Motion:
    return sine_motion()
