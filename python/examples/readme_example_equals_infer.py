"""The README's five-line example on the demo's CMFlow run, checked against `cmflow infer`.

Run from the repository root after `cargo run --release -- demo` and `pip install ./python`:

    python python/examples/readme_example_equals_infer.py [path/to/cmflow]

It predicts the first test pair as the README does, runs `cmflow infer --pc1 --pc2` on the same
two clouds, and prints the largest difference of each output (0 is expected: both call the
same library on the same CPU).
"""

import json
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import cmflow

# The README's example, verbatim.
model = cmflow.Model.load("runs/demo/runs/cmflow")            # a `cmflow train` run folder
pair = cmflow.Store("runs/demo/store").split("test")[0]       # dict of numpy arrays, store names
out = model.predict(pair["pc1"], pair["pc2"], dt=pair["dt"])  # (N, 5) clouds: x y z RCS v_r
print(out["flow"].shape, out["static_prob"][:5], out["transform"])


def read_safetensors(path):
    """{name: array} of a safetensors file: an 8-byte header length, a JSON header, the data."""
    data = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    dtypes = {"F32": np.float32, "U8": np.uint8}
    return {
        k: np.frombuffer(data[8 + n + t["data_offsets"][0] : 8 + n + t["data_offsets"][1]], dtype=dtypes[t["dtype"]]).reshape(t["shape"])
        for k, t in header.items()
        if k != "__metadata__"
    }


binary = sys.argv[1] if len(sys.argv) > 1 else "target/release/cmflow"
work = Path(tempfile.mkdtemp())
np.save(work / "a.npy", pair["pc1"])
np.save(work / "b.npy", pair["pc2"])
subprocess.run(
    [binary, "infer", "--checkpoint", "runs/demo/runs/cmflow/best.safetensors", "--pc1", work / "a.npy",
     "--pc2", work / "b.npy", "--columns", "x,y,z,rcs,v_r", "--dt", str(pair["dt"]), "--out", work / "infer"],
    check=True, capture_output=True,
)
(written,) = (work / "infer" / "pairs").glob("*.safetensors")
rust = read_safetensors(written)
print(f"pair {pair['id']}, {len(pair['pc1'])} points")
for key, name in [("flow", "flow"), ("static_prob", "static_prob"), ("transform", "radar2_from_radar1")]:
    print(f"{key}: max |Python - cmflow infer| = {float(np.abs(out[key] - rust[name].reshape(out[key].shape)).max()):.3g}")
print("static_mask equal:", bool((out["static_mask"] == (rust["static_mask"] == 1)).all()))
