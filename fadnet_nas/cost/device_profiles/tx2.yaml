# Device latency profile 'tx2' (fadnet_nas.cost.profiles): a per-layer roofline model
# fitted on the points below. Written by: python -m fadnet_nas.profile --fit-published
format: fadnet_nas.device_profile/1
name: tx2
description: NVIDIA Jetson TX2 (256-core Pascal GPU, 8 GB LPDDR4 shared); JetPack 4.4 (as the paper reports)
created_by: python -m fadnet_nas.profile --fit-published
datasheet: {peak_fp32_tflops: 0.665, bandwidth_gb_s: 59.7, balance_macs_per_byte: 5.5695, fitted_fraction_of_peak_macs: 0.8267,
  fitted_fraction_of_peak_bandwidth: 0.1281}
model: {kind: per-layer-roofline, macs_per_s: 274886592825.3384, bytes_per_s: 7649301869.42338, overhead_ms_per_layer: 0.11577690488203575,
  bytes_per_element: 4.0, balance_macs_per_byte: 35.936167446096604, balance_source: 'fitted, log-normal prior (sigma
    ln 4) around the datasheet balance 0.665 TFLOPS fp32 / 59.7 GB/s = 5.570 MAC/byte'}
accuracy:
  loo_errors: [0.101124, 0.002314, -0.0334, 0.348554]
  loo_mape_percent: 12.135
  loo_max_abs_percent: 34.855
  fit_errors: [0.007458, 0.00098, -0.017611, 0.00873]
points:
- encoder_ratio: 16
  decoder_ratio: 16
  height: 576
  width: 960
  latency_ms: 735.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Jetson TX2 (256-core Pascal GPU, 8 GB LPDDR4 shared)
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
  latency_ms: 335.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Jetson TX2 (256-core Pascal GPU, 8 GB LPDDR4 shared)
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
  latency_ms: 192.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Jetson TX2 (256-core Pascal GPU, 8 GB LPDDR4 shared)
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
  latency_ms: 111.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Jetson TX2 (256-core Pascal GPU, 8 GB LPDDR4 shared)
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
