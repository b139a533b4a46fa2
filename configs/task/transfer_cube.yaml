# Transfer Cube (paper Sec. V-A): top camera at the paper's DownRes 240x320.
name: transfer_cube
cameras: [top]
resolution: [240, 320]
render_quality: fast   # no shadows / multisampling: ~9 ms a frame instead of ~60 (train and eval alike)
episode_len: 400
stage_min_steps: 3
