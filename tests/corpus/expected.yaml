# The negative corpus: every file in broken/ has ONE mistake. Loading and compiling it
# must raise SpecError whose FIRST diagnostic is at exactly `line`:`column` (1-based)
# and whose message contains `message`. `covers` says which mistake the file makes.
# Checked by tests/test_corpus.py; a new file in broken/ needs an entry here.

- file: agent_param_without_q.yaml
  covers: "agent param without '?'"
  line: 8
  column: 15
  message: "agent parameters, and only they, are written with '?'"
- file: bad_enum.goc
  covers: "bad enum (dof)"
  line: 2
  column: 29
  message: "'xyzw' is not allowed here"
- file: bad_enum.yaml
  covers: "bad enum (kind)"
  line: 3
  column: 16
  message: "'ur10' is not allowed here"
- file: cloth_grasped_whole.yaml
  covers: "cloth grasped as a whole object"
  line: 11
  column: 36
  message: "is a cloth: grasp one of its keypoints"
- file: cross_of_scalar.yaml
  covers: "shape: cross of a scalar"
  line: 9
  column: 10
  message: "cross needs two 3-vectors"
- file: cycle_after.yaml
  covers: "cycle through after"
  line: 9
  column: 83
  message: "the plan has a cycle"
- file: cycle_order.goc
  covers: "cycle through after and order"
  line: 7
  column: 55
  message: "the plan has a cycle"
- file: disturbance_at_and_on.yaml
  covers: "disturbance with both at and on"
  line: 9
  column: 5
  message: "either 'at' a time or 'on' an event"
- file: disturbance_unknown_agent.goc
  covers: "disturbance on an unknown agent"
  line: 7
  column: 21
  message: "'robot3' is not an agent"
- file: disturbance_unknown_object.yaml
  covers: "disturbance on an unknown object"
  line: 9
  column: 26
  message: "'bleu' is not an object"
- file: dot_mismatch.goc
  covers: "shape: dot of mismatched shapes"
  line: 8
  column: 3
  message: "dot of shapes (3,) and (2,)"
- file: duplicate_step.goc
  covers: "duplicate step ids"
  line: 7
  column: 3
  message: "duplicate step id 'move'"
- file: duplicate_step.yaml
  covers: "duplicate step ids"
  line: 9
  column: 10
  message: "duplicate step id 'move'"
- file: duplicate_yaml_key.yaml
  covers: "duplicate YAML key"
  line: 6
  column: 3
  message: "duplicate key 'red'"
- file: fixture_grasped.yaml
  covers: "a fixture grasped"
  line: 7
  column: 36
  message: "'table_spot' is a fixture and cannot be grasped"
- file: goc_syntax.goc
  covers: ".goc syntax error"
  line: 6
  column: 1
  message: "unexpected '}'"
- file: goc_unknown_top_keyword.goc
  covers: "unknown top-level key (.goc)"
  line: 4
  column: 1
  message: "unknown keyword 'objective'"
- file: grasp_already_held.goc
  covers: "grasping an object already held"
  line: 7
  column: 15
  message: "is grasped at second.grasp while still held since first.grasp"
- file: index_out_of_range.yaml
  covers: "shape: index out of range"
  line: 9
  column: 5
  message: "index 3 out of range"
- file: missing_argument.yaml
  covers: "missing argument"
  line: 9
  column: 11
  message: "missing argument 'target'"
- file: missing_plan.yaml
  covers: "missing required top-level field"
  line: 1
  column: 1
  message: "missing required field 'plan'"
- file: race.yaml
  covers: "race on a keypoint"
  line: 10
  column: 10
  message: "uses red.center, which <?a> may be moving at that time"
- file: relation_too_many_args.yaml
  covers: "relation with too many arguments"
  line: 9
  column: 5
  message: "near() takes 3 arguments, got 4"
- file: release_unheld.goc
  covers: "releasing an object nobody holds (own action)"
  line: 8
  column: 13
  message: "release of red at drop.open, but nobody holds it"
- file: release_unheld.yaml
  covers: "releasing an object nobody holds (std place)"
  line: 7
  column: 37
  message: "release of red at drop.put, but nobody holds it"
- file: step_agents_unknown.goc
  covers: "plan step agents: naming an unknown agent"
  line: 6
  column: 61
  message: "unknown agent 'robot3'"
- file: too_many_args.yaml
  covers: "wrong arity: too many positional args"
  line: 9
  column: 11
  message: "pick_place() takes 4 arguments, got 5"
- file: rigid_grasped_by_two.yaml
  covers: "two agents grasping one rigid object in one synchronised stage (no release error after it)"
  line: 17
  column: 27
  message: "'bar' would be held by <?a> and <?b> at once (both grasp it at carry.grab): two agents cannot carry one rigid object"
- file: two_agents_hold.yaml
  covers: "two agents holding one rigid object without a sync stage"
  line: 17
  column: 10
  message: "'bar' would be held by <?a> (from hold_left.grab) and <?b>"
- file: unknown_action.goc
  covers: "unknown action"
  line: 5
  column: 9
  message: "unknown action 'pick_plase'"
- file: unknown_agent_bound.yaml
  covers: "agent bound by a name that does not exist"
  line: 7
  column: 37
  message: "'robot3' is not an agent"
- file: unknown_agent_key.yaml
  covers: "unknown key in an agent"
  line: 3
  column: 22
  message: "unknown field 'reech' in agents.left"
- file: unknown_function.yaml
  covers: "unknown function"
  line: 9
  column: 5
  message: "unknown function 'nrom'"
- file: unknown_keypoint.yaml
  covers: "unknown keypoint"
  line: 9
  column: 10
  message: "object 'red' has no keypoint 'top'"
- file: unknown_kwarg.goc
  covers: "unknown parameter name in kwargs"
  line: 6
  column: 23
  message: "stack() has no parameter 'bse'"
- file: unknown_library.goc
  covers: "unknown library in use"
  line: 2
  column: 10
  message: "unknown library 'extras'"
- file: unknown_library.yaml
  covers: "unknown library in uses"
  line: 2
  column: 13
  message: "unknown library 'extras'"
- file: unknown_name.goc
  covers: "unknown name in an expression"
  line: 8
  column: 20
  message: "unknown name 'bleu'"
- file: unknown_name_in_stage.goc
  covers: "unknown name in an action's stage"
  line: 7
  column: 24
  message: "unknown name 'obj'"
- file: unknown_object_key.goc
  covers: "unknown key in an object"
  line: 5
  column: 3
  message: "unknown field 'colour' in objects.red"
- file: unknown_relation.goc
  covers: "unknown relation"
  line: 9
  column: 3
  message: "unknown relation 'ontop'"
- file: unknown_stage_key.yaml
  covers: "unknown key in a stage"
  line: 12
  column: 9
  message: "unknown field 'waypoints' in actions.0.stages.0"
- file: unknown_stage_order.goc
  covers: "unknown stage in order"
  line: 9
  column: 7
  message: "has no stage 'lift'"
- file: unknown_step_after.yaml
  covers: "unknown step in after"
  line: 9
  column: 83
  message: "unknown step 'won'"
- file: unknown_top_key.yaml
  covers: "unknown top-level key"
  line: 6
  column: 1
  message: "unknown field 'goal' in the spec"
- file: value_as_constraint.yaml
  covers: "a value used as a constraint"
  line: 10
  column: 5
  message: "'distance(...)' is a value, not a constraint"
- file: wrong_type_number.goc
  covers: "wrong type: string for a number"
  line: 2
  column: 31
  message: "agents.left.reach: Input should be a valid number"
- file: wrong_type_number.yaml
  covers: "wrong type: word for a number"
  line: 3
  column: 33
  message: "agents.left.max_speed: Input should be a valid number"
- file: yaml_syntax.yaml
  covers: "YAML syntax error (unclosed flow mapping; PyYAML reports where it noticed)"
  line: 4
  column: 1
  message: "YAML syntax error"
- file: unquoted_agent_variable.yaml
  covers: "unquoted ?a inside a YAML flow list (read as a mapping)"
  line: 7
  column: 34
  message: "was read by YAML as a mapping"
- file: number_not_finite.yaml
  covers: "a number too large for a float (the fuzzer's 1e1000 tilt angle crashed the compiler)"
  line: 9
  column: 22
  message: "the number 1e999 is too large (not finite)"
- file: tilt_angle_out_of_range.yaml
  covers: "a tilt angle beyond pi"
  line: 9
  column: 5
  message: "angle must be a finite number within 0..3.14159"
- file: mistyped_keypoint.yaml
  covers: "a keypoint argument that is not one of its object's keypoints"
  line: 13
  column: 80
  message: "object 'brick' has no keypoint 'far_edn'"
