"""``make demo``: the main job (grows with the project; now: both robots stand 5 s, with metrics)."""

from __future__ import annotations

import json
from pathlib import Path

from hwbc.runner import EpisodeSpec, run_episode


def demo(out_dir: str | Path = "out/demo") -> int:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    failed = False
    for robot in ("go2", "g1"):
        result = run_episode(EpisodeSpec(robot=robot, controller="stand", duration_s=5.0))
        (out / f"{robot}_stand.json").write_text(
            json.dumps({k: v for k, v in result.items() if not k.startswith("_")}, indent=2)
        )
        m = result["metrics"]
        print(
            f"{robot:4s} stand 5 s: fell={result['fell']}  base height {m['base_height_mean']:.3f} m  "
            f"drift {m['base_height_drift'] * 1e3:.2f} mm  torque RMS {m['torque_rms']:.2f} N m  "
            f"real-time x{result['realtime_factor']:.1f}"
        )
        failed |= result["fell"]
    print(f"results in {out}/")
    return 1 if failed else 0
