# `rfdnet synth --randomize recipes/generalize/randomize-layout-sensor.yaml`: the layout and the sensor
# drawn per room, the shapes left as they are (row 56 found the warps of the default draws costing
# completion and IoU everywhere). Crowding reaches the scatter set's 1 m^2 per object, every floor
# object may leave the walls, rooms shrink to 0.8 of the walls rule's sides, and a third of the rooms
# are scanned by the tripod. The fused sensor and the scatter rule itself stay unseen.
stretch: 0.0
taper: 0.0
lean: 0.0
loose: [0.0, 1.0]
area_per_object: [1.0, 3.5]
room_scale: [0.8, 1.0]
tripod_share: 0.35
