# Device latency profile 'v100' (fadnet_nas.cost.profiles): a per-layer roofline model
# fitted on the points below. Written by: python -m fadnet_nas.profile --fit-published
format: fadnet_nas.device_profile/1
name: v100
description: NVIDIA Tesla V100 (Volta, 5120 CUDA cores, 16/32 GB HBM2); CUDA 10.2, PyTorch 1.4, cuDNN 7.6 (as the
  paper reports)
created_by: python -m fadnet_nas.profile --fit-published
datasheet: {peak_fp32_tflops: 15.7, bandwidth_gb_s: 900.0, balance_macs_per_byte: 8.7222, fitted_fraction_of_peak_macs: 0.772,
  fitted_fraction_of_peak_bandwidth: 1.6245}
model: {kind: per-layer-roofline, macs_per_s: 6059862864112.307, bytes_per_s: 1462067737706.1895, overhead_ms_per_layer: 0.04277087713820886,
  bytes_per_element: 4.0, balance_macs_per_byte: 4.144721005621471, balance_source: 'fitted, log-normal prior (sigma
    ln 4) around the datasheet balance 15.7 TFLOPS fp32 / 900.0 GB/s = 8.722 MAC/byte'}
accuracy:
  loo_errors: [-0.27647, 0.168442, -0.093309, -0.019987]
  loo_mape_percent: 13.955
  loo_max_abs_percent: 27.647
  fit_errors: [-0.044661, 0.100311, -0.06271, -0.00901]
points:
- encoder_ratio: 16
  decoder_ratio: 16
  height: 576
  width: 960
  latency_ms: 32.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla V100 (Volta, 5120 CUDA cores, 16/32 GB HBM2)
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
  latency_ms: 16.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla V100 (Volta, 5120 CUDA cores, 16/32 GB HBM2)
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
  latency_ms: 15.0
  source: 'FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair'
  date: '2021'
  device: NVIDIA Tesla V100 (Volta, 5120 CUDA cores, 16/32 GB HBM2)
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
  device: NVIDIA Tesla V100 (Volta, 5120 CUDA cores, 16/32 GB HBM2)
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
