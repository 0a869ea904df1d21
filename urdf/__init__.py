"""Robot description files written for this project (dVRK PSM, IREP surrogate, palpation tool)."""
from pathlib import Path

DIR = Path(__file__).resolve().parent
