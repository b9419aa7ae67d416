# written by fuzz/make-seeds from the JSON config
NAME: "UniCorrn"
IMG_SIZE: [ 128, 96 ]
PATCH_SIZE: 16
BIDIRECTIONAL: True
IMG_POS_EMBED: "RoPE100"
BACKBONE:
  IMAGE:
    NAME: "CrocoV2_Encoder"
    DEPTH: 2
    NUM_HEADS: 4
    EMBED_DIM: 64
    MLP_RATIO: 4
    QKV_BIAS: True
    ACTIVATION: "gelu"
    ATTN_DROP: 0.0
    PROJ_DROP: 0.0
    DROP_PATH: 0.0
    RETURN_INTERMEDIATE: False
    USE_FLASH_ATTN: False
  POINT_CLOUD:
    NAME: "PTv3_Encoder"
    IN_CHANNELS: 3
    STRIDE: [ 2, 2 ]
    ENC_DEPTHS: [ 1, 2, 1 ]
    ENC_CHANNELS: [ 16, 16, 32 ]
    ENC_NUM_HEADS: [ 1, 1, 2 ]
    ENC_PATCH_SIZE: [ 64, 64, 64 ]
    PROJECT_DIM: False
    MLP_RATIO: 4
    QKV_BIAS: True
    QK_SCALE: "None"
    ATTN_DROP: 0.0
    PROJ_DROP: 0.0
    DROP_PATH: 0.3
    PRE_NORM: True
    SHUFFLE_ORDERS: False
    ENABLE_RPE: False
    ENABLE_FLASH: False
    REPLACE_BN_NORM: True
FEAT_ENCODER:
  NAME: "UnifiedFeatureEncoder"
  IMG_ENC_EMBED_DIM: 64
  PCD_ENC_EMBED_DIM: 32
  DEC_EMBED_DIM: 32
  DEC_DEPTH: 2
  NUM_HEADS: 2
  MLP_RATIO: 4
  QKV_BIAS: True
  ACTIVATION: "gelu"
  POINT_ORDER: [ "z", "z-trans", "hilbert", "hilbert-trans" ]
  MODAL_NORM: True
  NORM_MEM: True
  FUSION_ATTN_DROP: 0.0
  PROJ_DROP: 0.0
  DROP_PATH: 0.0
  POINT_CLOUD_PATCH_SIZE: 64
  IMG_UPSAMPLER:
    NAME: "CatMLPUpsampler2D"
    BBONE_CHANNEL: 64
    ENC_CHANNEL: 32
    UPSCALE_FACTOR: 4
    DEC_CHANNEL: 24
    MLP_RATIO: 4
  PCD_UPSAMPLER:
    NAME: "PTv3Upsampler3D"
    BBONE_DIMS: [ 16 ]
    ENC_EMBED_DIM: 32
    DEC_DIMS: [ 24 ]
    DEC_DEPTHS: [ 2 ]
    NUM_HEADS: [ 2 ]
    PATCH_SIZE: [ 64 ]
    POINT_ORDER: [ "z", "z-trans", "hilbert", "hilbert-trans" ]
    MLP_RATIO: 4
    QKV_BIAS: True
    QK_SCALE: "None"
    ATTN_DROP: 0.0
    PROJ_DROP: 0.0
    DROP_PATH: 0.3
    PRE_NORM: True
    ENABLE_RPE: False
DECODER:
  NAME: "QueryMatchingDecoder"
  DEC_EMBED_DIM: 24
  POS_EMBED_DIM: 16
  DEC_DEPTH: 2
  NUM_HEADS: 1
  MLP_RATIO: 4
  QKV_BIAS: True
  ACTIVATION: "gelu"
  POINT_ORDER: [ "z", "z-trans", "hilbert", "hilbert-trans" ]
  NORM_MEM: True
  K: 4
  FUSION_ATTN_DROP: 0.0
  QUERY_CROSS_ATTN_DROP: 0.0
  PROJ_DROP: 0.0
  DROP_PATH: 0.0
  LAST_LAYER_RES_ONLY: False
