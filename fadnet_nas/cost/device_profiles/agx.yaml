# Device latency profile 'agx' (fadnet_nas.cost.profiles): a per-layer roofline model
# fitted on the points below. Written by: python -m fadnet_nas.profile --fit-published
format: fadnet_nas.device_profile/1
name: agx
description: NVIDIA Jetson AGX Xavier (512-core Volta GPU, 32 GB LPDDR4x shared); JetPack 4.4 (as the paper reports)
created_by: python -m fadnet_nas.profile --fit-published
datasheet: {peak_fp32_tflops: 1.41, bandwidth_gb_s: 136.5, balance_macs_per_byte: 5.1648, fitted_fraction_of_peak_macs: 0.9796,
  fitted_fraction_of_peak_bandwidth: 0.1975}
model: {kind: per-layer-roofline, macs_per_s: 690586949800.7913, bytes_per_s: 26963156051.177326, overhead_ms_per_layer: 0.07309288984632194,
  bytes_per_element: 4.0, balance_macs_per_byte: 25.612244667872893, balance_source: 'fitted, log-normal prior (sigma
    ln 4) around the datasheet balance 1.41 TFLOPS fp32 / 136.5 GB/s = 5.165 MAC/byte'}
accuracy:
  loo_errors: [0.047268, 0.019474, -0.04624, 0.261104]
  loo_mape_percent: 9.352
  loo_max_abs_percent: 26.11
  fit_errors: [0.003071, 0.008502, -0.023317, 0.010997]
points:
- encoder_ratio: 16
  decoder_ratio: 16
  height: 576
  width: 960
  latency_ms: 258.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Jetson AGX Xavier (512-core Volta GPU, 32 GB LPDDR4x shared)
  spec:
    name: fadnet++
    encoder_ratio: 16
    decoder_ratio: 16
    encoder_channels: [2, 4, 8, 16, 32, 64]
    decoder_channels: [32, 16, 8, 4, 2, 2]
    redir_channels: 2
    correlation: {stride: 8}
    max_disp: 192
    block: residual
    input_channels: 3
    min_input_width: 512
- encoder_ratio: 8
  decoder_ratio: 8
  height: 576
  width: 960
  latency_ms: 113.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Jetson AGX Xavier (512-core Volta GPU, 32 GB LPDDR4x shared)
  spec:
    name: fadnet-m
    encoder_ratio: 8
    decoder_ratio: 8
    encoder_channels: [2, 4, 8, 16, 32, 64]
    decoder_channels: [32, 16, 8, 4, 2, 2]
    redir_channels: 2
    correlation: {stride: 8}
    max_disp: 192
    block: residual
    input_channels: 3
    min_input_width: 512
- encoder_ratio: 4
  decoder_ratio: 4
  height: 576
  width: 960
  latency_ms: 68.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Jetson AGX Xavier (512-core Volta GPU, 32 GB LPDDR4x shared)
  spec:
    name: fadnet-s
    encoder_ratio: 4
    decoder_ratio: 4
    encoder_channels: [2, 4, 8, 16, 32, 64]
    decoder_channels: [32, 16, 8, 4, 2, 2]
    redir_channels: 2
    correlation: {stride: 8}
    max_disp: 192
    block: residual
    input_channels: 3
    min_input_width: 512
- encoder_ratio: 2
  decoder_ratio: 1
  height: 576
  width: 960
  latency_ms: 43.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Jetson AGX Xavier (512-core Volta GPU, 32 GB LPDDR4x shared)
  spec:
    name: fadnet-t
    encoder_ratio: 2
    decoder_ratio: 1
    encoder_channels: [2, 4, 8, 16, 32, 64]
    decoder_channels: [32, 16, 8, 4, 2, 2]
    redir_channels: 2
    correlation: {stride: 8}
    max_disp: 192
    block: residual
    input_channels: 3
    min_input_width: 512
