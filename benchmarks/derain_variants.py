"""The cost columns of the chapter's Table 3 for every registered RRBC variant (needs the
``train`` extra: the models are built in PyTorch and exported).

    python benchmarks/derain_variants.py [--repeats 5]

Each variant at its registered defaults (plus the 16-channel, 3-stage LSTM depth 7 that the
paper-variant run trains) is exported untrained to ONNX and timed on onnxruntime on a
480x320 image (median of ``--repeats``; all rows in one process, so their ratios compare).
Speed does not depend on the weights; quality does, and needs trained models of equal
budget (benchmarks/derain.py scores the trained ones).

Writes results/derain_variants.json.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from clearlane.derain.export import export_onnx
from clearlane.derain.infer import Derainer
from clearlane.derain.model import count_parameters, create_model, list_models
from common import median_seconds, parse_args


def main() -> None:
    args = parse_args(__doc__, repeats=5)
    configs = [(name, {}) for name in list_models()]
    configs.append(("rrbc_lstm_d7", {"channels": 16, "stages": 3}))
    probe = np.random.default_rng(0).integers(0, 256, (320, 480, 3), dtype=np.uint8)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in configs:
            model = create_model(name, **kw)
            label = name + (f" ({kw['channels']} ch, {kw['stages']} stages)" if kw else "")
            path = Path(tmp) / f"{name}_{len(rows)}.onnx"
            export_onnx(model, path, variant=name, meta={"model_args": kw})
            net = Derainer(path)
            seconds = median_seconds(lambda net=net: net(probe), args.repeats)
            rows[label] = {
                "config": model.config,
                "parameters": count_parameters(model),
                "receptive_field_px": model.receptive_field,
                "seconds_480x320": seconds,
            }
    print("| variant | recurrence | depth | channels | stages | params | s per 480x320 |")
    print("|---|---|---|---|---|---|---|")
    for label, r in rows.items():
        c = r["config"]
        print(
            f"| {label} | {c['recurrence']} | {c['depth']} | {c['channels']} | {c['stages']} | "
            f"{r['parameters']:,} | {r['seconds_480x320']:.3f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "derain_variants.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
