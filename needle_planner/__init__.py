"""Planning for a tendon-driven ribbon needle: constant-curvature plans through waypoints."""

# The software's version, in every plan, recording and CAN log it makes (setup.py and
# package.xml carry the same; test_install checks they agree).
__version__ = "0.1.0"
