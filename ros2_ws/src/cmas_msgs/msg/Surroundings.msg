# What one robot senses around it: the other robots within its sensing range, one message per
# robot per control step (O(N) messages a step), published by the simulator on the relative
# topic `surroundings` (e.g. /follower_3/surroundings) for the robot's safety filter
# (cmas_common.safety). Static obstacles and the arena are the scenario's, known to every robot.
#
# Frames and units: positions in the common world frame (header.frame_id), metres; headings in
# radians, counter-clockwise from the world x axis.

std_msgs/Header header        # stamp: the simulated time of the step the message belongs to

string[] agent_id             # the robots sensed, by id
float64[] x                   # m, their centres as last sensed
float64[] y                   # m
float64[] heading             # rad; NaN where unknown
float64[] age                 # s between the sensing and the stamp (0: sensed at the stamp)
