import sys
from pathlib import Path

# tests/references.py holds the independent derivations the tests compare against.
sys.path.insert(0, str(Path(__file__).parent))
