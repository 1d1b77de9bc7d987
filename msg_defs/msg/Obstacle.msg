# A convex obstacle given by its vertices (m): a polygon in the xy plane for 2D plans, a
# polyhedron for 3D plans. A non-convex vertex set is taken as its convex hull.
geometry_msgs/Point[] vertices
