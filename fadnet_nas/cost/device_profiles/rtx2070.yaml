# Device latency profile 'rtx2070' (fadnet_nas.cost.profiles): a per-layer roofline model
# fitted on the points below. Written by: python -m fadnet_nas.profile --fit-published
format: fadnet_nas.device_profile/1
name: rtx2070
description: NVIDIA GeForce RTX 2070 (Turing, 2304 CUDA cores, 8 GB GDDR6); CUDA 10.2, PyTorch 1.4, cuDNN 7.6 (as
  the paper reports)
created_by: python -m fadnet_nas.profile --fit-published
datasheet: {peak_fp32_tflops: 7.46, bandwidth_gb_s: 448.0, balance_macs_per_byte: 8.3259, fitted_fraction_of_peak_macs: 0.8913,
  fitted_fraction_of_peak_bandwidth: 0.4267}
model: {kind: per-layer-roofline, macs_per_s: 3324602508694.0903, bytes_per_s: 191156125489.0973, overhead_ms_per_layer: 0.03440353805861729,
  bytes_per_element: 4.0, balance_macs_per_byte: 17.392079381121956, balance_source: 'fitted, log-normal prior (sigma
    ln 4) around the datasheet balance 7.46 TFLOPS fp32 / 448.0 GB/s = 8.326 MAC/byte'}
accuracy:
  loo_errors: [0.009139, 0.010596, -0.038003, 0.090022]
  loo_mape_percent: 3.694
  loo_max_abs_percent: 9.002
  fit_errors: [0.001012, 0.005571, -0.01623, 0.009267]
points:
- encoder_ratio: 16
  decoder_ratio: 16
  height: 576
  width: 960
  latency_ms: 53.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA GeForce RTX 2070 (Turing, 2304 CUDA cores, 8 GB GDDR6)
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
  latency_ms: 25.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA GeForce RTX 2070 (Turing, 2304 CUDA cores, 8 GB GDDR6)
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
  latency_ms: 17.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA GeForce RTX 2070 (Turing, 2304 CUDA cores, 8 GB GDDR6)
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
  latency_ms: 13.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA GeForce RTX 2070 (Turing, 2304 CUDA cores, 8 GB GDDR6)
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
