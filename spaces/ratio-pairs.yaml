# The default search space: encoder and decoder ratios over the FADNet++ backbone,
# everything else fixed by the base spec. The published ladder (2,1) (4,4) (8,8) (16,16)
# lies inside it.
name: ratio-pairs
base: fadnet++.yaml
params:
  encoder_ratio: {low: 1, high: 16}
  decoder_ratio: {low: 1, high: 16}
