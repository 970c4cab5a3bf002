# recipes/render.py: a trained controller on a high-resolution (512^2) or SPH simulator, after online
# adaptation of z on that simulator (adaptation_trajectories exploratory episodes), written as a video.
checkpoint: ???            # a training checkpoint (runs/<exp>/<run>/checkpoint.pt)
resolution: 512
solver: mpm                # or sph
adaptation_trajectories: 2 # the paper's protocol: 2 trajectories on the unseen scene, then act
seed: 0
size: 512
fps: 30
out: render.mp4
taichi:
  arch: cpu
  num_threads: null

hydra:
  run:
    dir: runs/render/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
