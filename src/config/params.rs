//! The state dict a configuration implies: every parameter's name and shape
//! (buffers excluded). Used to build formula weights and to check files.

use super::{ModelConfig, CORR_EMB, CORR_HIDDEN, HEAD_DIM};

/// (name, shape) of every learned parameter, in state-dict naming.
pub fn parameter_shapes(cfg: &ModelConfig) -> Vec<(String, Vec<usize>)> {
    let mut p: Vec<(String, Vec<usize>)> = Vec::new();
    let lin = |p: &mut Vec<(String, Vec<usize>)>, name: &str, i: usize, o: usize| {
        p.push((format!("{name}.weight"), vec![o, i]));
        p.push((format!("{name}.bias"), vec![o]));
    };
    let conv = |p: &mut Vec<(String, Vec<usize>)>, name: &str, ci: usize, co: usize, k: usize| {
        p.push((format!("{name}.weight"), vec![co, ci, k, k]));
        p.push((format!("{name}.bias"), vec![co]));
    };
    let c = cfg.latent_dim;
    conv(&mut p, "fnet.conv1", 3, c / 2, 7);
    let chans = [c / 2, c / 4 * 3, c, c];
    let mut cin = c / 2;
    for (i, &co) in chans.iter().enumerate() {
        let l = format!("fnet.layer{}", i + 1);
        conv(&mut p, &format!("{l}.0.conv1"), cin, co, 3);
        conv(&mut p, &format!("{l}.0.conv2"), co, co, 3);
        if i > 0 {
            conv(&mut p, &format!("{l}.0.downsample.0"), cin, co, 1);
        }
        conv(&mut p, &format!("{l}.1.conv1"), co, co, 3);
        conv(&mut p, &format!("{l}.1.conv2"), co, co, 3);
        cin = co;
    }
    conv(&mut p, "fnet.conv2", chans.iter().sum(), 2 * c, 3);
    conv(&mut p, "fnet.conv3", 2 * c, c, 1);
    lin(&mut p, "corr_mlp.fc1", cfg.support().pow(4), CORR_HIDDEN);
    lin(&mut p, "corr_mlp.fc2", CORR_HIDDEN, CORR_EMB);
    let d = cfg.input_dim();
    if cfg.uses_camera() {
        lin(&mut p, "cam_proj", 6, d);
        p.push(("cam_norm.weight".into(), vec![d]));
        p.push(("cam_norm.bias".into(), vec![d]));
    }
    let hd = cfg.hidden_size;
    let inner = HEAD_DIM * cfg.num_heads;
    let mh = cfg.mlp_hidden();
    let u = "updateformer";
    lin(&mut p, &format!("{u}.input_transform"), d, hd);
    lin(&mut p, &format!("{u}.flow_head"), hd, 2);
    lin(&mut p, &format!("{u}.vis_conf_head"), hd, 2);
    p.push((
        format!("{u}.virual_tracks"),
        vec![1, cfg.num_virtual_tracks, 1, hd],
    ));
    let attn_block = |p: &mut Vec<(String, Vec<usize>)>, b: &str, attn: &str, cross: bool| {
        let mut lin = |name: String, i: usize, o: usize| {
            p.push((format!("{name}.weight"), vec![o, i]));
            p.push((format!("{name}.bias"), vec![o]));
        };
        lin(format!("{b}.{attn}.to_q"), hd, inner);
        lin(format!("{b}.{attn}.to_kv"), hd, 2 * inner);
        lin(format!("{b}.{attn}.to_out"), inner, hd);
        lin(format!("{b}.mlp.fc1"), hd, mh);
        lin(format!("{b}.mlp.fc2"), mh, hd);
        if cross {
            p.push((format!("{b}.norm_context.weight"), vec![hd]));
            p.push((format!("{b}.norm_context.bias"), vec![hd]));
        }
    };
    for i in 0..cfg.time_depth {
        attn_block(&mut p, &format!("{u}.time_blocks.{i}"), "attn", false);
    }
    if cfg.uses_view_blocks() {
        for i in 0..cfg.view_depth {
            attn_block(&mut p, &format!("{u}.view_blocks.{i}"), "attn", false);
        }
    }
    for i in 0..cfg.space_depth {
        attn_block(
            &mut p,
            &format!("{u}.space_virtual_blocks.{i}"),
            "attn",
            false,
        );
        attn_block(
            &mut p,
            &format!("{u}.space_point2virtual_blocks.{i}"),
            "cross_attn",
            true,
        );
        attn_block(
            &mut p,
            &format!("{u}.space_virtual2point_blocks.{i}"),
            "cross_attn",
            true,
        );
    }
    p
}
