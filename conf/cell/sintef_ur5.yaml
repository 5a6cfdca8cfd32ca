# Our model of the SINTEF cell (seed Fig 7.1, 7.3, 7.9): UR5 on a pedestal, camera housing + L-shaped suction
# gripper, Kinect mount, table, bin. The full default description is binpick_core.cell.DEFAULT_SPEC (README:
# "The cell model"); any key here overrides it. On the command line use ++ (add or override), since this file
# holds only the name: `++cell.bin.enabled=false`, `++cell.bin.yaw=0.3`.
name: sintef_ur5
