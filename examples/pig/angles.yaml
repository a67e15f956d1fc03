# Keyframes of joint angles for the PIG template (axis-angle, degrees, in each bone's
# rest frame: x runs nose-to-tail, y to the pig's left, z up). Bones not named stay at rest.
keyframes:
  - {}
  - {neck1: [0, -15, 10], head: [0, -10, 0], RF_leg: [0, 35, 0], LF_leg: [0, -25, 0],
     R_leg: [0, -30, 0], L_leg: [0, 30, 0], tail1: [0, -30, 15], R_ear: [25, 0, 0]}
  - {neck1: [0, 10, -10], head: [0, 10, 0], RF_leg: [0, -25, 0], LF_leg: [0, 35, 0],
     RF_knee: [0, -40, 0], R_leg: [0, 30, 0], L_leg: [0, -30, 0], L_knee: [0, 45, 0],
     tail1: [0, -20, -20], L_ear: [-25, 0, 0], jaw: [0, 15, 0]}
  - {}
rotation: [0, 0, 30]
translation: [0.1, 0.0, 0.0]
