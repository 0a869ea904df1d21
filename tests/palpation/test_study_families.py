"""The studies' family list is the suite's, in print order."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from _study import FAMILIES  # noqa: E402

from palpation.suite import FAMILIES as SUITE  # noqa: E402


def test_studies_print_every_family_of_the_suite_once():
    assert sorted(FAMILIES) == sorted(SUITE) and len(set(FAMILIES)) == len(FAMILIES)
