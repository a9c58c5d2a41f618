"""A moving-train study from Python: run it, open its NetCDF with xarray, plot the worst wheelset.

    .venv/bin/python docs/examples/moving_train_study.py [OUT_DIR]

Three cars of the default Shinkansen 300 at 200 km/h over the 30 m box girder, shaken by TCU068
scaled to 25 gal lateral under the `fixed-approaches` model (the ground under the approach
tracks at rest). The same run is `vrbi simulate moving_train --cars 3 --pga 25 --approach
fixed-approaches --out OUT_DIR`; here every step is in reach of the user's own code.
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import xarray as xr  # noqa: E402

from vrbi_ros.engine.studies.scenario import load_scenario  # noqa: E402
from vrbi_ros.engine.studies.simulate import Simulation  # noqa: E402
from vrbi_ros.io.netcdf import write_run  # noqa: E402


def main(out: Path) -> dict:
    # 1. A scenario: the bundled moving_train with a few overrides (every field: docs/model.md, vehicle.md)
    scenario = load_scenario("moving_train").with_overrides(
        cars=3, record="tcu068", pga_lateral_gal=25.0, excitation={"model": "fixed-approaches"})
    # 2. Run it: the whole coupled train-track-bridge run, then its summary (the `--json` keys)
    sim = Simulation(scenario)
    result = sim.run()
    s = result.summary
    print(f"max YQ {s['max_yq']:.4f} ({s['level']}) at car {s['worst']['car']}, "
          f"wheelset {s['worst']['wheelset']}, t = {s['worst']['time_s']:.3f} s")
    for name, c in s["criteria"].items():
        if c["applicable"]:
            print(f"  {name:<12} peak {c['peak']:.4g} against {c['limit']:g}: "
                  f"{'exceeded' if c['exceeded'] else 'within'}")
    # 3. The time histories as NetCDF, opened with xarray
    out.mkdir(parents=True, exist_ok=True)
    path = write_run(out / "moving_train.nc", result, {"summary": s})
    ds = xr.open_dataset(path, engine="scipy")
    # the summary and the file's coordinates number cars and wheelsets alike, from 1 (car 1 leads)
    car, wheelset = s["worst"]["car"], s["worst"]["wheelset"]
    yq = ds["yq"].sel(car=car, wheelset=wheelset)
    # 4. A figure: YQ of the worst wheelset against time, with the paper's limits
    fig, ax = plt.subplots(figsize=(8, 3.5), layout="constrained")
    ax.plot(ds["time"], yq, lw=0.8, label=f"car {car}, wheelset {wheelset}")
    for limit, style in ((1.5, "--"), (2.0, ":")):
        ax.axhline(limit, color="k", ls=style, lw=0.8, label=f"YQ = {limit} (Yang & Wu 2002)")
    ax.set_xlabel("time from the static start [s]")
    ax.set_ylabel("YQ [-]")
    ax.set_title("Worst wheelset: TCU068 25 gal lateral, fixed approaches, 3 cars at 200 km/h")
    ax.legend(loc="upper left", fontsize=8)
    png = out / "worst_wheelset_yq.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    ds.close()
    return {"netcdf": path, "figure": png, "max_yq": float(yq.max()), "summary_max_yq": s["max_yq"]}


if __name__ == "__main__":
    print(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/example")))
