"""Where FRIDA's depth-fog sweep errs: the graph's horizon and inflection row against the depth maps'.

Not a test; run it to reproduce the README's paragraph "Why the FRIDA sweep reads low at 200 and 300
m": `.venv/bin/python -m tests.export.measure_frida_rows [--frida ../shared/data/frida] [--model M]
[--airlight 255]`.
Each clear scene's road plane is fitted to its depth map (`road_plane`, as `frida_depth_check` does
for the median over the scenes); a scene whose fit leaves more than 1 % is not a plane there and is
left out. Fog of each sweep distance is added by the depth map (`add_fog`), the frame goes
through the visibility graph, and the graph's v_h (where it found a vanishing point) and v_i are
compared with the plane's horizon and its inflection row v_h + kλ/2.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from fogsight.export.cli import export_on_demand
from fogsight.export.evaluation.suite import FRIDA_AIRLIGHT, FRIDA_SWEEP_M, add_fog, frida_depth_m
from fogsight.export.evaluation.visibility import frida_camera, road_plane
from fogsight.runtime.images import read_image
from fogsight.runtime.models import resolve_model, set_exporter
from fogsight.runtime.visibility import VisibilityEstimator

MAX_RESIDUAL = 0.01


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frida", default="../shared/data/frida")
    parser.add_argument("--model", default=None)
    parser.add_argument("--airlight", type=float, default=FRIDA_AIRLIGHT, help="A∞ of the added fog (255)")
    args = parser.parse_args()
    set_exporter(export_on_demand)
    folder = Path(args.frida)
    camera = frida_camera(folder)
    estimator = VisibilityEstimator(resolve_model("visibility", args.model), camera, threads=1)
    scenes = []
    for path in sorted((folder / "clear").glob("*.png")):
        depth = frida_depth_m(folder / "depth_cm" / path.name.replace("LIma", "Dmap"))
        plane = road_plane(depth, camera)
        if plane is not None and plane[2] <= MAX_RESIDUAL:
            scenes.append((read_image(path), depth, plane))
    lams = [lam for _, _, (lam, _, _) in scenes]
    horizons = [v_h for _, _, (_, v_h, _) in scenes]
    print(
        f"{len(scenes)} scenes with a road plane: horizon {statistics.median(horizons):.2f} "
        f"(camera model {camera.horizon_row():.2f}), λ {statistics.median(lams):.1f} px "
        f"(camera model {camera.lam():.1f})"
    )
    for distance in FRIDA_SWEEP_M:
        k = 3.0 / distance
        horizon_errors, row_errors = [], []
        for rgb, depth, (lam, v_h, _) in scenes:
            result = estimator(add_fog(rgb, depth, k, args.airlight))
            if not result.valid or result.v_i is None:
                continue
            if result.vp_found:
                horizon_errors.append(result.v_h - v_h)
            row_errors.append(result.v_i - (v_h + k * lam / 2.0))
        if not row_errors:
            print(f"{distance:5.0f} m: no estimate")
            continue
        separation = k * statistics.median(lams) / 2.0
        horizon = (
            f"median {statistics.median(horizon_errors):+.2f} px (n = {len(horizon_errors)})"
            if horizon_errors
            else "no vanishing point"
        )
        print(
            f"{distance:5.0f} m: separation {separation:5.2f} px; horizon {horizon}; inflection row "
            f"median {statistics.median(row_errors):+.2f} px, {min(row_errors):+.2f} … "
            f"{max(row_errors):+.2f} (n = {len(row_errors)})"
        )


if __name__ == "__main__":
    main()
