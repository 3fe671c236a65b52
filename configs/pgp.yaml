# PGP / GC-PGP model and training defaults (loaded into gcpgp_opt.predict.train.PGPFileConfig).
# Values = GC-PGP's nuPlan config (pgp_gcpgp.md §2-§6, §10): 150,530 trainable parameters.
# `gcpgp-opt train` sets model.route_conditioning and model.node_feat_size from --variant, and its
# --epochs / --batch-size / --lr / --pretrain-epochs / --train-num-samples / --seed flags override `train`.
model:
  node_feat_size: 8          # [-] x, y, heading, stop-line, crosswalk, carpark, boundary, red-light flags
  target_feat_size: 5        # [-] ego history: x [m], y [m], v [m/s], a [m/s^2], yaw rate [rad/s]
  agent_feat_size: 6         # [-] agent history: the same 5 + type flag (0 vehicle, 1 VRU)
  emb_size: 16               # [-] per-step embedding before every GRU
  enc_size: 32               # [-] GRU hidden size = node encoding size
  num_gat_layers: 2          # [-] residual graph-attention layers (successor + proximal adjacency)
  pi_h1_size: 32             # [-] policy MLP hidden sizes (edge MLP 98-32-32-1, terminal MLP 64-32-32-1)
  pi_h2_size: 32
  horizon: 16                # [nodes] traversal length
  num_samples: 1000          # [-] K sampled traversals / trajectories per sample
  agg_emb_size: 128          # [-] traversal attention size
  agg_num_heads: 32          # [-] traversal attention heads (head size 4)
  lv_dim: 5                  # [-] latent variable z
  dec_hidden_size: 128       # [-] LVM hidden layer
  op_len: 16                 # [points] output waypoints, 0.5 s apart (8 s)
  num_modes: 10              # [-] k-means clusters = output modes
  cluster_time_stride: 3     # [steps] k-means features = waypoints 0, 3, ..., 15 (12-d)
  kmeans_max_iter: 100       # [-] Lloyd iteration cap (stops earlier when no label changes)
  route_conditioning: none   # none | hard | hard-train | soft (set by --variant)
  soft_mask_init: 1.0        # [-] initial beta of the soft mask (logit bonus of on-route slots)
train:
  epochs: 10                 # [epochs] total, including pre-training
  batch_size: 32             # [samples]
  lr: 0.001                  # [-] AdamW initial learning rate (PGP main config)
  weight_decay: 0.01         # [-] AdamW weight decay (PyTorch default)
  lr_step_epochs: 10         # [epochs] StepLR period
  lr_gamma: 0.5              # [-] StepLR factor
  grad_clip_norm: 10.0       # [-] global gradient-norm clip
  pretrain_epochs: 0         # [epochs] teacher-forced GT traversals first (GC-PGP stage 1 uses 20)
  min_ade_weight: 1.0        # [-] weight of minADE_10 over the clustered modes [m]
  bc_weight: 0.5             # [-] weight of the traversal behaviour-cloning NLL [nats]
  loss_aggregation: sum      # sum (PGP) | mean (nuPlan's aggregate_objectives: (minADE + 0.5 BC) / 2)
  train_num_samples: null    # [-] K during training (null = model.num_samples)
  val_num_samples: null      # [-] K during validation (null = model.num_samples)
  seed: 0                    # [-] training generator seed (the CLI sets it from --seed)
