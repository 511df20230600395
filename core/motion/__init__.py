"""The landmark model of Sec. 4: a four-region first-order-motion model (keypoints and
Jacobians) with the paper's extra losses, its data, training, checkpoints and inference."""
