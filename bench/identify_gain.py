"""Which poses would teach an identification most: the information gain of aim poses on other days.

Usage: PYTHONPATH=src python bench/identify_gain.py identified.json  (the output of `cdpr identify -o`,
catenary with compliant towers at mosaic-30m); prints, per day, the local times and the gain [nat] of a
sample at each aim pose (every 2 h) with the nominal IK's tensions. When the identification estimated
the cameras' calibration errors, the candidates carry them too (``pose.camera_pose_errors``).
"""
import sys

import json, numpy as np
from cabletrack.plant import load_plant
from cabletrack.cdpr.identify import Identification, Samples, information_gain
from cabletrack.control.nominal import home_lengths, nominal_model
from cabletrack.optics import trajectory
from cabletrack.pose.sensitivity import camera_pose_errors
from cabletrack.sun import day_times
p = load_plant("mosaic-30m")
d = json.load(open(sys.argv[1]))
q = d["parameters"]
r = Identification([x["name"] for x in q], [x["unit"] for x in q], np.array([x["estimate"] for x in q]),
                   np.array(d["covariance"]), np.array([x["sigma"] for x in q]), np.array([x["prior_sigma"] for x in q]), np.zeros(len(q)), [])
with_cameras = len(r.indices("cam_")) > 0
mdl = nominal_model(p, "catenary", towers="compliant")
home = home_lengths(p, "catenary", towers="compliant")
for day in ("2026-06-21", "2026-03-20", "2026-12-21"):
    t = day_times(day, p.site.timezone, "2h")
    t, a = trajectory(p, t, trackable_only=True)
    ik = [mdl.ik(T, np.zeros(3)) for T in a.T_W_R]
    s = Samples(a.T_W_R, [x.unstretched_lengths for x in ik], [x.tensions for x in ik], home)
    g = information_gain(p, r, s, kinematics="catenary", towers="compliant",
                         pose_errors=camera_pose_errors(p, s.T_W_R) if with_cameras else None)
    print(day, [f"{x:%H:%M}" for x in t.tz_convert(p.site.timezone)], np.round(g, 2).tolist())
