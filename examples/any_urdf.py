"""The same robust adaptive controller on any fixed-base URDF robot: Panda or UR5 from example-robot-data.

    python examples/any_urdf.py --robot panda           # simulate, print the RMS, replay live in meshcat
    python examples/any_urdf.py --robot ur5 --no-viz    # headless
    python examples/any_urdf.py --html replay.html      # a self-contained replay for any browser

Nothing here is specific to the robot: the preset (robots/panda.toml, robots/ur5.toml)
names example-robot-data's URDF, the plant's friction and deadzone per joint, the
reference and the gains; `RobustAdaptiveController` is the class used on the paper's robots.
"""
import argparse

from adaptive_rb import visualize
from adaptive_rb.controllers import RobustAdaptiveController
from adaptive_rb.metrics import rms_error
from adaptive_rb.presets import load_preset
from adaptive_rb.simulate import simulate


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=["panda", "ur5"], default="panda")
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds (default 5)")
    parser.add_argument("--no-viz", action="store_true", help="do not start meshcat")
    parser.add_argument("--html", metavar="FILE", help="write a self-contained HTML replay")
    args = parser.parse_args(argv)

    preset = load_preset(args.robot)
    robot = preset.build_robot()        # Pinocchio model + visual meshes, grippers locked by the preset
    print(f"{robot.name}: {robot.nv} joints {robot.joint_names}")
    sim = preset.simulation
    plant = preset.build_plant(robot)
    controller = preset.build_controller("robust_adaptive", plant=plant)
    print(f"controller: {type(controller).__name__}", isinstance(controller, RobustAdaptiveController))
    result = simulate(plant, controller, preset.build_reference(), args.duration, control_dt=sim["control_dt"],
                      substeps=sim["substeps"], integrator=sim["integrator"], controller_name="robust_adaptive")

    transient = min(sim["transient"], 0.5 * args.duration)
    for name, rms in zip(robot.joint_names, rms_error(result, transient)):
        print(f"  {name:<24} RMS {rms * 1e3:8.3f} mrad")

    if args.html:
        print("wrote", visualize.export_html(result, robot, args.html, transient=transient))
    if not args.no_viz:
        replay = visualize.live(result, robot)   # solid: q(t); translucent green: q_d(t)
        print(f"meshcat: {replay.url}  (Ctrl-C to quit)", flush=True)
        replay.serve_forever()


if __name__ == "__main__":
    main()
