# The lab description for gocmpc's UR5e backend (see docs/real-robot.md).
#
# Everything here is a fact about the physical lab, not about a task: a task spec names its
# agents ("left", "right") and this file says which arm each one is, where it stands and how
# fast it may move. Units: metres, seconds, radians. Frames: world z up, table top at z = 0.
# Unknown keys are errors, so a misspelt limit is never silently ignored.

agents:
  left:
    ip: 192.168.1.101               # the arm's control box (fixed address, same subnet as this PC)
    # Base pose in the world [x, y, z, roll, pitch, yaw] (R = Rz Ry Rx). Calibrate it
    # (docs/real-robot.md, "Calibrating base poses"): a few mm of error here is a few mm of
    # error at every grasp.
    base: [0.0, -0.45, 0.0, 0.0, 0.0, 1.5708]
    # Tool centre point in the flange frame, UR style [x, y, z, rx, ry, rz]; set on the arm
    # at start-up with setTcp. 0.15 m: the fingertip centre of a Robotiq Hand-E.
    tcp_offset: [0.0, 0.0, 0.15, 0.0, 0.0, 0.0]
    # Tool-down orientation (world rpy) that commanded angles are relative to.
    neutral: [3.14159265, 0.0, 0.0]
    # A pneumatic gripper on the control box's standard outputs: closing sets DO0 high and
    # DO1 low, opening the reverse. bank: standard | configurable | tool; active: high | low.
    # close_time (s, default 1.0): from the close command to a firm grip, and from the open
    # command to letting go. The outputs cannot tell, so the observation reports the gripper
    # closed (open) close_time after a close (open), the controller holds the arm still till
    # then, and when another arm hands an object to this one (it opens in the same command as
    # this one closes) that arm opens close_time after this one was told to close. Measure
    # it; too short drops the object, too long only waits.
    gripper: {kind: digital_output, bank: standard, close_pins: [0], open_pins: [1], active: high,
              close_time: 1.0}
    max_speed: 0.25                 # m/s, TCP; the servo limiter never exceeds it
    max_accel: 1.0                  # m/s^2, TCP
    max_angular_speed: 1.0          # rad/s, on each commanded angle
    max_tilt: 0.8                   # rad, |roll| and |pitch| relative to tool-down
    # The TCP must stay inside this world-frame box (keep it clear of the table, the other
    # arm and the camera mount; z lower bound above the table by the finger length).
    workspace: {lower: [-0.35, -0.75, 0.01], upper: [0.35, -0.15, 0.45]}
    # Radius of the capsule from the flange to the TCP that stands for the gripper when the
    # safety layer checks the clearance between the arms (docs/collisions.md).
    tool_radius: 0.05
    servo:
      frequency: 500                # Hz: 500 for e-Series (UR5e), 125 for CB3
      lookahead: 0.1                # s, servoL lookahead time (0.03..0.2): higher is smoother, laggier
      gain: 300                     # servoL proportional gain (100..2000): higher is stiffer

  right:
    ip: 192.168.1.102
    base: [0.0, 0.45, 0.0, 0.0, 0.0, -1.5708]
    tcp_offset: [0.0, 0.0, 0.16, 0.0, 0.0, 0.0]
    # A Robotiq gripper through its URCap socket on the arm (host defaults to the arm's ip).
    # close_time (s, default 2.0): the longest a close may take to report an object (or an
    # open to report it opened); no report within close_time halts the run. When another
    # arm hands an object to this one, that arm opens only once this gripper reports it holds.
    # A full stroke takes about 0.6 s at speed 255; raise close_time with a low speed.
    gripper: {kind: robotiq, port: 63352, speed: 255, force: 100, close_time: 2.0}
    max_speed: 0.25
    max_accel: 1.0
    workspace: {lower: [-0.35, 0.15, 0.01], upper: [0.35, 0.75, 0.45]}
    servo: {frequency: 500, lookahead: 0.1, gain: 300}

keypoints:
  host: 127.0.0.1                   # listen address; 0.0.0.0 to accept a tracker on another PC
  port: 5005                        # UDP; JSON lines {"t", "frame", "keypoints"}
  max_age: 0.3                      # s; an older watched keypoint stops the arms
  startup_timeout: 2.0              # s to wait at start for every watched keypoint
  age_from: message                 # message: age from "t" (clocks must agree, e.g. chrony);
                                    # receipt: age from arrival (clock-free, hides camera lag)
  # Extra frames a tracker may send in, as [x, y, z, roll, pitch, yaw] in the world
  # (docs/real-robot.md, "Calibrating the camera frame").
  frames:
    camera: [0.6, 0.0, 0.9, 3.14159265, 0.0, 1.5708]
  # watch: [red.center, blue.center]  # default: every keypoint the task uses
  clock_skew: 0.05                  # s; a message stamped further in the future is dropped
  max_coordinate: 100.0             # m; a coordinate beyond this is dropped as absurd
  max_datagram: 16384               # bytes; a larger datagram is dropped whole
  silence_timeout: 2.0              # s without any datagram -> fault, the run ends; send
                                    # {"t": ..., "keypoints": {}} as a heartbeat when blind

safety:
  plan_deadline: 0.3                # s without a new plan -> decelerate to a stop
  stop_decel: 2.0                   # m/s^2 used by servoStop
  on_workspace_violation: clamp     # clamp: move plan points onto the box; stop: refuse and halt
  max_servo_gap: 0.1                # s; a servo tick (or reply) later than this halts the run
  watchdog_frequency: 10.0          # Hz; the controller stops the arm if we go quiet longer
  min_clearance: 0.02               # m; a plan bringing two arms' bodies closer is refused
                                    # (null: no arm-to-arm check, for arms that cannot meet)
  on_clearance_violation: hold      # hold: every arm stops and resumes with the next plan that
                                    # keeps the clearance; halt: the first refusal halts the run
  max_refusals: 20                  # refused commands in a row that halt the run under hold
