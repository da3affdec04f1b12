# The rendered benchmark for bigger studies (python optimize.py dataset=rendered_large): dataset=rendered with
# more, longer sequences, up to 3 people, more occluders and every camera mode of the generator
# (glamr.scenes.synthetic). The issue's camera kinds map onto it as follows:
#   static    -> camera.modes static (fixed, looking at the people's start)
#   pan       -> camera.modes pan (fixed position, turns to follow)
#   dolly     -> camera.modes dolly (translates with the followed point at a fixed offset)
#   orbit     -> camera.modes orbit (circles the followed point)
#   following -> the followed point of pan / dolly / orbit: one person at a time (camera.follow: switch, the
#                schema's default; a new person every camera.switch_seconds) with a lag, so people leave the
#                view and come back; dolly is the following camera that moves with them
#   hand-held -> camera.jitter_prob (the schema's 0.5): the share of sequences with Ornstein-Uhlenbeck rotation
#                and position jitter (camera.jitter_deg, camera.jitter_m) on top of any mode
# Scene names are large_000, large_001, ... (split: large), so the default split's videos, scene records and
# results (test_000, ...) are never mistaken for these; still give each study its own results_dir=....
# About 24 x 20 s x 30 fps = 14,400 frames: hours of CPU (render + front end); see benchmarks/rendered_split.py.
defaults:
  - rendered
  - _self_
split: large
num_sequences: 24
seconds: [10.0, 30.0]
people: [1, 3]
camera:
  modes: [static, pan, dolly, orbit]
render:
  occluders: 2
