"""Robust adaptive control of the XY table (Jung et al. 2015, experiment 1), replayed in meshcat.

    python examples/xy_table.py                     # simulate, print the RMS, replay live in meshcat
    python examples/xy_table.py --no-viz            # headless
    python examples/xy_table.py --html replay.html  # a self-contained replay for any browser

The plant (ball-screw axes with stick-slip friction, a deadzone, disturbances), the
reference q_d = (2 sin 0.2t, 2 sin 0.25t) mm and the gains all come from
robots/xy_table.toml; `adaptive-rb compare xy_table` runs every controller on it.
"""
import argparse

from adaptive_rb import visualize
from adaptive_rb.metrics import rms_error
from adaptive_rb.presets import load_preset


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    parser.add_argument("--no-viz", action="store_true", help="do not start meshcat")
    parser.add_argument("--html", metavar="FILE", help="write a self-contained HTML replay")
    args = parser.parse_args(argv)

    preset = load_preset("xy_table")
    sim = preset.simulation
    # the true plant (unknown to the controller), the reference, the gains, q0/v0 and the step settings
    result = preset.simulate("robust_adaptive", duration=args.duration)

    transient = min(sim["transient"], 0.5 * args.duration)
    for axis, rms in zip("XY", rms_error(result, transient)):
        print(f"{axis}: RMS tracking error {rms * 1e3:.4f} mm after t = {transient:g} s")

    robot = preset.build_robot()
    if args.html:
        print("wrote", visualize.export_html(result, robot, args.html, transient=transient))
    if not args.no_viz:
        replay = visualize.live(result, robot)   # solid: q(t); translucent green: q_d(t)
        print(f"meshcat: {replay.url}  (Ctrl-C to quit)", flush=True)
        replay.serve_forever()


if __name__ == "__main__":
    main()
