"""A short session of the PyPI client visca-over-ip against a VISCA endpoint.

Usage: visca_session.py HOST PORT [drive-and-hang]

Prints one JSON object of what it read back. With drive-and-hang it starts a pan and then
sleeps, to be killed as a controller that dies mid-move.
"""
import json
import sys
import time

from visca_over_ip import Camera

host, port = sys.argv[1], int(sys.argv[2])
cam = Camera(host, port)
if len(sys.argv) > 3 and sys.argv[3] == "drive-and-hang":
    cam.pantilt(8, 0)
    print("driving", flush=True)
    time.sleep(3600)

out = {"start": cam.get_pantilt_position(), "start_zoom": cam.get_zoom_position()}
# Positive speed: VISCA's code 02 (right), whatever the client's docstring says.
cam.pantilt(8, 0)
time.sleep(0.2)
cam.pantilt(0, 0)
time.sleep(0.3)
out["after_right"] = cam.get_pantilt_position()
cam.pantilt(0, 6)
time.sleep(0.2)
cam.pantilt(0, 0)
time.sleep(0.3)
out["after_down"] = cam.get_pantilt_position()
cam.pantilt(24, 20, 800, -160)
time.sleep(1.5)
out["absolute"] = cam.get_pantilt_position()
cam.zoom(5)
time.sleep(0.2)
cam.zoom(0)
time.sleep(0.2)
out["after_zoom_in"] = cam.get_zoom_position()
cam.zoom_to(0.5)
time.sleep(1.5)
out["zoom_to_half"] = cam.get_zoom_position()
cam.save_preset(4)
cam.pantilt_home()
cam.zoom_to(0.0)
# The head's field of view runs at up to 20 deg/s: 13 to 60 deg takes some 2.5 s.
time.sleep(3.0)
out["home"] = cam.get_pantilt_position()
out["home_zoom"] = cam.get_zoom_position()
cam.recall_preset(4)
time.sleep(3.0)
out["preset"] = cam.get_pantilt_position()
out["preset_zoom"] = cam.get_zoom_position()
out["focus"] = cam.get_focus_mode()
out["missed"] = cam.num_missed_responses
cam.close_connection()
print(json.dumps(out), flush=True)
