# Device latency profile 't4' (fadnet_nas.cost.profiles): a per-layer roofline model
# fitted on the points below. Written by: python -m fadnet_nas.profile --fit-published
format: fadnet_nas.device_profile/1
name: t4
description: NVIDIA Tesla T4 (Turing, 2560 CUDA cores, 16 GB GDDR6, 70 W); CUDA 10.2, PyTorch 1.4, cuDNN 7.6 (as
  the paper reports)
created_by: python -m fadnet_nas.profile --fit-published
datasheet: {peak_fp32_tflops: 8.14, bandwidth_gb_s: 320.0, balance_macs_per_byte: 12.7188, fitted_fraction_of_peak_macs: 0.4522,
  fitted_fraction_of_peak_bandwidth: 0.288}
model: {kind: per-layer-roofline, macs_per_s: 1840500303380.8435, bytes_per_s: 92161609628.89935, overhead_ms_per_layer: 0.029617449114934698,
  bytes_per_element: 4.0, balance_macs_per_byte: 19.970357622787365, balance_source: 'fitted, log-normal prior (sigma
    ln 4) around the datasheet balance 8.14 TFLOPS fp32 / 320.0 GB/s = 12.719 MAC/byte'}
accuracy:
  loo_errors: [-0.108169, 0.066283, -0.07943, 0.159294]
  loo_mape_percent: 10.329
  loo_max_abs_percent: 15.929
  fit_errors: [-0.011323, 0.030583, -0.031234, 0.009838]
points:
- encoder_ratio: 16
  decoder_ratio: 16
  height: 576
  width: 960
  latency_ms: 91.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla T4 (Turing, 2560 CUDA cores, 16 GB GDDR6, 70 W)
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
  latency_ms: 37.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla T4 (Turing, 2560 CUDA cores, 16 GB GDDR6, 70 W)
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
  device: NVIDIA Tesla T4 (Turing, 2560 CUDA cores, 16 GB GDDR6, 70 W)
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
  latency_ms: 15.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla T4 (Turing, 2560 CUDA cores, 16 GB GDDR6, 70 W)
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
