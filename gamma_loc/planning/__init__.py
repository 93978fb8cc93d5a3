"""The planning stage: one mission-core protocol (``protocol``), two strategies behind it
(``mission``: the paper's single-source planner; ``multi``: every source plus exploration),
made by ``factory.make_mission``; Fisher information, heading search, step policies, stopping
(``stop``), the mission history (``history``) and the in-process loop (``loop``). No ROS."""
