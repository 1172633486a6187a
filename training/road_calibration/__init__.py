"""Road calibration: a camera's pose, focal length, bird's-eye view and thresholds from its
own unlabelled frames (``lanetorch calibrate-road``; docs/calibrate-road.md).

Modules, in the order the calibration uses them: :mod:`.inputs` (frames), :mod:`.evidence`
(line segments and their vanishing point), :mod:`.hood` (the bonnet), :mod:`.start` (the
bird's-eye start for a camera), :mod:`.detections` (the head's confident lanes),
:mod:`.lane_lines` (their tangents), :mod:`.focal` (dash period), :mod:`.thresholds`
(self-training), :mod:`.calibrate` (the stages), :mod:`.report` (report and pictures).
"""
