# FADNet-S widths with a normalised correlation (correlation.normalize: channels): each pixel's
# features standardised over channels before the correlation, a Pearson correlation in [-1, 1]. Same
# parameters as the published network (its released weights load, but were trained without it);
# trained from scratch it matches hundreds of steps earlier (benchmarks/README.md).
name: fadnet-s-ncc
encoder_ratio: 4
decoder_ratio: 4
encoder_channels: [2, 4, 8, 16, 32, 64]   # levels 1/2 ... 1/64, times encoder_ratio
decoder_channels: [32, 16, 8, 4, 2, 2]    # levels 1/32 ... 1/1, times decoder_ratio
redir_channels: 2                         # conv_redir beside the correlation, times encoder_ratio
correlation:
  normalize: channels
  stride: 8   # after the 1/8 features; range and provisioned_range are left derived:
              # range = max_disp // 8 + 16 = 40, provisioned_range = 400 // 8 + 16 = 66 (as released)
max_disp: 192
block: residual             # Dual-ResBlock; "plain" gives the Dual-Conv (DispNetC/CRL) baseline
input_channels: 3
min_input_width: 512
