"""Regenerate ufcmt_frequencies.json from the bundled model (review the diff!).

Usage: python tests/validation/golden/regenerate.py
"""

import json
from pathlib import Path

from mstmm.eigen import natural_frequencies
from mstmm.modelfile import default_model_path, load_model

res = natural_frequencies(load_model(default_model_path()), fmax_hz=1200.0)
out = Path(__file__).with_name("ufcmt_frequencies.json")
out.write_text(json.dumps({"model": "mstmm/models/ufcmt.toml", "fmax_hz": 1200.0,
                           "frequencies_hz": res.frequencies_hz.tolist()}, indent=1) + "\n")
print(f"wrote {out}: {len(res)} modes")
