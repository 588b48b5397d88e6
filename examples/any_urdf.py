"""The same robust adaptive controller on any fixed-base URDF robot, with no hand tuning.

    python examples/any_urdf.py --robot panda             # a shipped preset: simulate, print the RMS, meshcat
    python examples/any_urdf.py --robot ur10 --no-viz     # any example-robot-data arm, headless
    python examples/any_urdf.py --robot my_arm.urdf --html replay.html   # your own URDF, a browser replay

``--robot`` takes whatever ``adaptive-rb run`` takes: a preset (robots/panda.toml names
example-robot-data's URDF, the plant per joint, the reference and the gains) or any robot
``adaptive_rb.load_robot`` loads, which then runs on its default preset (a plant and reference
derived from the URDF, written out by ``adaptive-rb init``) with gains scaled from the model.
"""
import argparse

from adaptive_rb import visualize
from adaptive_rb.experiments import joint_units, prepare
from adaptive_rb.metrics import rms_error


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="panda",
                        help="preset name, example-robot-data name or URDF path (default panda)")
    parser.add_argument("--lock", nargs="+", metavar="JOINT", help="joints to lock (default: the preset's, or "
                        "for a robot its finger and gripper joints)")
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds (default 5)")
    parser.add_argument("--no-viz", action="store_true", help="do not start meshcat")
    parser.add_argument("--html", metavar="FILE", help="write a self-contained HTML replay")
    args = parser.parse_args(argv)

    preset = prepare(args.robot, duration=args.duration, lock_joints=args.lock,
                     transient=None if args.duration > 2.0 else 0.25 * args.duration)
    robot = preset.build_robot()        # Pinocchio model + visual meshes, grippers locked
    print(f"{robot.name}: {robot.nv} joints {robot.joint_names}")
    result = preset.simulate("robust_adaptive")
    transient = preset.simulation["transient"]
    for name, rms, unit in zip(robot.joint_names, rms_error(result, transient), joint_units(robot)):
        print(f"  {name:<24} RMS {rms * 1e3:8.3f} m{unit} after t = {transient:g} s")

    if args.html:
        print("wrote", visualize.export_html(result, robot, args.html, transient=transient))
    if not args.no_viz:
        replay = visualize.live(result, robot)   # solid: q(t); translucent green: q_d(t)
        print(f"meshcat: {replay.url}  (Ctrl-C to quit)", flush=True)
        replay.serve_forever()


if __name__ == "__main__":
    main()
