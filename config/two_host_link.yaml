# A radio link of 2 Mbit/s or more between the robot and the base station (docs/ros.md, "Two
# hosts"): `gamma-loc up ... --params config/two_host_link.yaml` on the host that runs the mapper.
# The voxel cloud is the one topic that can outgrow such a link: capped here to
# 16 B x 19000 voxels / 5 s = 61 kB/s, 25 % of 2 Mbit/s (README, "Link budget").
radiation_mapper:
  ros__parameters:
    voxels_min_period: 5.0        # s: at most one voxel cloud per 5 s, the newest when it ends
    voxels_change_only: true      # an unchanged cloud is not resent
    max_published_voxels: 19000   # the most probable voxels; the source table is not capped
