# python demo.py                      the synthetic chain (what `make demo` runs): train both networks briefly,
#                                     optimize synthetic moving-camera scenes with every method, print metrics
# python demo.py video=<file>         the real-video pipeline (conf/video.yaml, glamr.video.demo)
# python demo.py videos=<folder>      every video file of a folder, each into <paths.log_dir>/video/<name>
# python demo.py -m video=a.mp4,b.mp4 one Hydra job per video; a failed video does not stop the others
# Every setting of conf/video.yaml applies (track.*, pose.*, export.*, fov_deg, ...); their defaults and the
# synthetic chain's keys (retrain, ckpt_dir, scenes, quick): glamr/video/config.py (VideoConfig).
defaults:
  - video
  - _self_
  - hydra: default

task_name: demo
