"""The application layer: a robot behind the search loop, and the programs around it.

`session` (the closed loop with a robot: `run_session`), `executor` (`RobotExecutor`),
`cli` (`palpate`), `settings`, `report`, `viewer`, `replay`, `study` and
`study_spec` (the study runner), `reachability` (what the robot cannot press, as a
restricted region of the chart). It imports `robots` and `hw_interfaces` like any
other code; the palpation core never imports it.
"""
