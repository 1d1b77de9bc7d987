"""What a live view shows of the suite (no ROS): how a plan and its obstacles are drawn (shared
by the RViz markers and the Foxglove scene), the Foxglove scene itself, and the requests a
browser console sends, checked like any other request."""
