# The default search space: encoder and decoder ratios over the FADNet++ backbone with a normalised
# correlation (fadnet++-ncc.yaml: correlation.normalize: channels), everything else fixed by the base
# spec. Its supernet and its front learn to match within the main job's minutes; ratio-pairs.yaml is
# the same space over the released correlation. The ladder (2,1) (4,4) (8,8) (16,16) lies inside it
# as fadnet-t/s/m/++-ncc.
name: ratio-pairs-ncc
base: fadnet++-ncc.yaml
params:
  encoder_ratio: {low: 1, high: 16}
  decoder_ratio: {low: 1, high: 16}
