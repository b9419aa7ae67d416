NAME: UniCorrn
IMG_SIZE: [ 512, 384 ]
BACKBONE:
  IMAGE:
    DEPTH: 24  # c
    DROP_PATH: 0.
    QK_SCALE: None
    ACT: "gelu"
  ORDER: [ "z", "z-trans" ]
  FLAG: True
LIST:
  - 1
  - 2
---
