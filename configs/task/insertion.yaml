# Insertion (paper Sec. V-A): top camera at the paper's DownRes 240x320.
name: insertion
cameras: [top]
resolution: [240, 320]
render_quality: fast
episode_len: 400
stage_min_steps: 3
