# The calibration checklist of FAN (paper, "Foresight Action Normalization"): the motion primitives P and the
# embodiment-level motion range R that the 8 calibration trajectories must cover together, abstracted from
# the anticipated deployment scenarios with no task data. `calibrate` reports live which items are covered
# and refuses to freeze while a required item is missing (unless forced).
#   kind: primitive (a phase between contact changes) | range (a spatial or kinematic requirement)
#   group: which part of R a range item belongs to (for reports)
#   required: freeze refuses a calibration set that misses a required item
name: fan_paper_piper_x
trajectories: 8
items:
  # -- motion primitives P
  - {id: reach,  kind: primitive, required: true, description: "move the open gripper from a rest pose to a target in the workspace"}
  - {id: grasp,  kind: primitive, required: true, description: "close the gripper at a target (contact made)"}
  - {id: push,   kind: primitive, required: true, description: "move along the table at low height with the gripper closed, as against an object"}
  - {id: pick,   kind: primitive, required: true, description: "grasp, then lift the closed gripper off the table"}
  - {id: place,  kind: primitive, required: true, description: "lower the closed gripper to the table, open it and retreat"}
  - {id: rotate, kind: primitive, required: true, description: "turn the wrist with the gripper closed, as turning a held object"}
  # -- motion range R: workspace regions and heights
  - {id: region_left,   kind: range, group: workspace, required: true, description: "reach the left part of the workspace (base yaw to the left)"}
  - {id: region_center, kind: range, group: workspace, required: true, description: "reach the centre of the workspace"}
  - {id: region_right,  kind: range, group: workspace, required: true, description: "reach the right part of the workspace (base yaw to the right)"}
  - {id: region_near,   kind: range, group: workspace, required: true, description: "work close to the base (elbow folded)"}
  - {id: region_far,    kind: range, group: workspace, required: true, description: "work near the edge of the reach (arm extended)"}
  - {id: height_low,    kind: range, group: heights,   required: true, description: "gripper at table height"}
  - {id: height_high,   kind: range, group: heights,   required: true, description: "gripper well above the table (lifted objects, high shelves)"}
  # -- motion directions
  - {id: direction_lateral,      kind: range, group: directions, required: true, description: "sweep left and right across the workspace"}
  - {id: direction_forward_back, kind: range, group: directions, required: true, description: "move away from and towards the base"}
  - {id: direction_vertical,     kind: range, group: directions, required: true, description: "move up and down"}
  # -- wrist motions
  - {id: wrist_pitch,  kind: range, group: wrist, required: true, description: "flex the wrist up and down (joint5) over most of its range"}
  - {id: wrist_roll,   kind: range, group: wrist, required: true, description: "roll the gripper (joint6) both ways"}
  - {id: forearm_roll, kind: range, group: wrist, required: true, description: "roll the forearm (joint4) both ways"}
  # -- gripper operation
  - {id: gripper_open_close, kind: range, group: gripper, required: true,  description: "open the gripper fully and close it fully"}
  - {id: gripper_partial,    kind: range, group: gripper, required: false, description: "hold the gripper at intermediate openings"}
  # -- single-arm and bimanual coordination
  - {id: single_arm,           kind: range, group: coordination, required: true,  description: "the active (right) arm alone, the other arm still at home with its gripper closed"}
  - {id: bimanual_symmetric,   kind: range, group: coordination, required: true,  description: "both arms doing mirrored motions at the same time"}
  - {id: bimanual_asymmetric,  kind: range, group: coordination, required: true,  description: "one arm holds still while the other works"}
  - {id: bimanual_handover,    kind: range, group: coordination, required: false, description: "one arm hands a (virtual) object to the other in the centre"}
