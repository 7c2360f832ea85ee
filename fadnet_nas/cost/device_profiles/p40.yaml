# Device latency profile 'p40' (fadnet_nas.cost.profiles): a per-layer roofline model
# fitted on the points below. Written by: python -m fadnet_nas.profile --fit-published
format: fadnet_nas.device_profile/1
name: p40
description: NVIDIA Tesla P40 (Pascal, 3840 CUDA cores, 24 GB GDDR5); CUDA 10.2, PyTorch 1.4, cuDNN 7.6 (as the
  paper reports)
created_by: python -m fadnet_nas.profile --fit-published
datasheet: {peak_fp32_tflops: 11.76, bandwidth_gb_s: 346.0, balance_macs_per_byte: 16.9942, fitted_fraction_of_peak_macs: 0.5257,
  fitted_fraction_of_peak_bandwidth: 0.7283}
model: {kind: per-layer-roofline, macs_per_s: 3091303801282.1987, bytes_per_s: 251986265526.96008, overhead_ms_per_layer: 0.060346430580953965,
  bytes_per_element: 4.0, balance_macs_per_byte: 12.267747191766922, balance_source: 'fitted, log-normal prior (sigma
    ln 4) around the datasheet balance 11.76 TFLOPS fp32 / 346.0 GB/s = 16.994 MAC/byte'}
accuracy:
  loo_errors: [-0.045126, 0.015603, 0.003623, -0.025364]
  loo_mape_percent: 2.243
  loo_max_abs_percent: 4.513
  fit_errors: [-0.005857, 0.009858, 0.001809, -0.005981]
points:
- encoder_ratio: 16
  decoder_ratio: 16
  height: 576
  width: 960
  latency_ms: 60.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla P40 (Pascal, 3840 CUDA cores, 24 GB GDDR5)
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
  latency_ms: 31.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla P40 (Pascal, 3840 CUDA cores, 24 GB GDDR5)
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
  latency_ms: 23.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla P40 (Pascal, 3840 CUDA cores, 24 GB GDDR5)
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
  latency_ms: 20.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla P40 (Pascal, 3840 CUDA cores, 24 GB GDDR5)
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
