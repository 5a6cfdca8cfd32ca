# Seed §7.5 / ch. 8.1: 14 x 20 x 27 = 7560 test grasps, 5 repetitions, planners x objectives, 5 s per attempt.
planners: [LBKPIECE1, RRTConnect, SBL]
objectives: [length, clearance, work, statecost]
regions: [bin]
repetitions: 5
chunk_size: 180
resume: true
time_limit: 5.0
