"""Robust adaptive control of a 2-link arm in a vertical plane (Jung et al. 2015, experiment 2).

    python examples/two_link_arm.py                     # simulate, print the RMS, replay live in meshcat
    python examples/two_link_arm.py --no-viz            # headless
    python examples/two_link_arm.py --html replay.html  # a self-contained replay for any browser

The plant (gravity, Tustin friction, deadzone), the reference q_d = (0.1, 0.15) sin(0.4t) rad
and the gains come from robots/two_link_arm.toml. The controller knows none of the
plant: it adapts bounds K̂, friction θ̂_f, deadzone d̂ and the funnel gain ρ̂ online.
"""
import argparse

from adaptive_rb import visualize
from adaptive_rb.metrics import funnel_violations, rms_error
from adaptive_rb.presets import load_preset


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=15.0, help="simulated seconds (default 15)")
    parser.add_argument("--no-viz", action="store_true", help="do not start meshcat")
    parser.add_argument("--html", metavar="FILE", help="write a self-contained HTML replay")
    args = parser.parse_args(argv)

    preset = load_preset("two_link_arm")
    sim = preset.simulation
    # the true plant (unknown to the controller), the reference, the gains, q0/v0 and the step settings
    result = preset.simulate("robust_adaptive", duration=args.duration)

    transient = min(sim["transient"], 0.5 * args.duration)
    rms = rms_error(result, transient)
    outside = funnel_violations(result, transient)
    for j, name in enumerate(result.meta["joint_names"]):
        print(f"{name}: RMS {rms[j] * 1e3:.3f} mrad, {outside[j]} steps outside the funnel F(t)")

    robot = preset.build_robot()
    if args.html:
        print("wrote", visualize.export_html(result, robot, args.html, transient=transient))
    if not args.no_viz:
        replay = visualize.live(result, robot)   # solid: q(t); translucent green: q_d(t)
        print(f"meshcat: {replay.url}  (Ctrl-C to quit)", flush=True)
        replay.serve_forever()


if __name__ == "__main__":
    main()
