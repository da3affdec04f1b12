"""Real videos: frames (PyAV), people tracks (HOG + MediaPipe + SORT), initial pose fit, exports.

Stage 1 (:mod:`.track`) and stage 2 (:mod:`.pose_fit`) turn a video into a scene record
(:mod:`glamr.scenes.record`); the global optimizer (:mod:`glamr.optim`) does the rest and :mod:`.export`
writes BVH, overlay and world-view videos and a viser scene. ``python demo.py video=<file>`` runs it all
(:func:`glamr.video.demo.run_video`). The optional ``video`` extra (``pip install -e .[video]``) brings
MediaPipe, OpenCV, PyAV, lap, filterpy and viser; every model ships inside those packages.
"""
