"""The tracked tip: a simulation of where the tip really goes in tissue and what a tracker
reports of it (tissue), the tip state estimated from those reports and the commanded motion
(estimator), and its deviation from the executing plan (deviation). No ROS."""
