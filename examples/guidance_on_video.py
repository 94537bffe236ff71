"""The paper's guidance on a video file, through hgtool's public API: for each frame, where
the coloured object is and the force divided force guidance would put on the stick.

    python examples/guidance_on_video.py VIDEO [RIG.toml]

(A video of your own object; or the simulated camera's: `hgtool record --sim --trials 1
--out r.mcap && hgtool export lerobot r.mcap --root ds` writes it to
ds/videos/observation.images.wrist/chunk-000/file-000.mp4.) The stick is taken to rest at
the centre.
"""

import sys

import cv2

import hgtool

rig = hgtool.load_rig(sys.argv[2] if len(sys.argv) > 2 else None)
detector = hgtool.Detector.for_rig(rig)
guidance = hgtool.DividedForceGuidance.for_rig(rig)
video = cv2.VideoCapture(sys.argv[1])
fps = video.get(cv2.CAP_PROP_FPS) or rig.camera.fps
frame_no = 0
while True:
    ok, image = video.read()
    if not ok:
        break
    image = cv2.resize(image, (rig.camera.width, rig.camera.height))
    target = detector.detect(image)
    force = guidance.step(target, joy=(0.0, 0.0), dt=1 / fps)
    where = f"offset ({target.offset_u:+6.1f}, {target.offset_v:+6.1f}) px" if target.detected \
        else "not seen"
    print(f"{frame_no:5d}  {where:32}  {force.category:9}  force ({force.fx:+.2f}, {force.fy:+.2f})")
    frame_no += 1
