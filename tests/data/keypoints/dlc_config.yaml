    # Project definitions (do not edit)
Task: bee
scorer: lab
date: Jun1
multianimalproject: false
identity:

    # Project path (change when moving around)
project_path: /home/lab/bee-lab-2024-06-01

    # Annotation data set configuration (and individual video cropping parameters)
video_sets:
  /home/lab/videos/cam4.mp4:
    crop: 0, 1440, 0, 1080
bodyparts:
- head
- thorax
- abdomen
- L1_tip

    # Fraction of video to start/stop when extracting frames for labeling/refinement
start: 0
stop: 1
numframes2pick: 20

    # Plotting configuration
skeleton:
- - head
  - thorax
- - thorax
  - abdomen
- - thorax
  - L1_tip
skeleton_color: black
pcutoff: 0.6
dotsize: 12
alphavalue: 0.7
colormap: rainbow

    # Training,Evaluation and Analysis configuration
TrainingFraction:
- 0.95
iteration: 0
default_net_type: resnet_50
default_augmenter: default
snapshotindex: -1
batch_size: 8
