# ACT's transformer: all 7 decoder layers used (the original code uses only the first by mistake).
name: act_transformer
d_model: 512
nhead: 8
dim_feedforward: 3200
n_encoder_layers: 4
n_decoder_layers: 7
first_decoder_layer_only: false
dropout: 0.1
