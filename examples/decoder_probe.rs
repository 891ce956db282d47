//! Diagnostic: does the GPL decoder G draw images off the code manifold? Trains E and G as
//! an autoencoder (L1 reconstruction, as `gr` and `bioslam` train G) on the first segment
//! of a protocol, then decodes five kinds of codes and prints, for each, the share of
//! saturated pixels (< 0.01 or > 0.99) and the pixel spread across the images:
//! the codes of real frames; midpoints of two real codes; codes whose every entry is taken
//! from a random real code (the empirical marginals, drawn independently); draws of the
//! diagonal Gaussian of the real codes' per-entry mean and variance; and the mean code.
//! `cargo run --release --example decoder_probe -- protocols/dev/campus.toml [epochs]`
//! (`LOSS=mse`: train G by the mean squared reconstruction instead; `LR=x`: Adam's rate;
//! `OUT=linear` or `OUT=clip`: the decoder's last layer, `decoder_output`).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use lifelong_bench::gpl::train::{gaussian, pixel_spread, saturated, share};
use lifelong_bench::gpl::{DecoderOutput, Gpl, GplConfig};
use lifelong_bench::nn::optim::{Adam, AdamConfig};
use lifelong_bench::nn::{Graph, Tensor};
use lifelong_bench::registry::Registry;
use lifelong_bench::runner::{prepare, RunOptions};
use rand::SeedableRng;
use rand_chacha::rand_core::RngCore;
use rand_chacha::ChaCha8Rng;

/// A uniform index below `n` (the modulo bias is negligible for these sizes).
fn below(rng: &mut ChaCha8Rng, n: usize) -> usize {
    rng.next_u32() as usize % n
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let ctx = prepare(args[1].as_ref(), Registry::builtin(), RunOptions { quiet: true, ..RunOptions::default() })?;
    let epochs: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(15);
    // LOSS=mse: the mean squared reconstruction instead of L1.
    let mse = std::env::var("LOSS").is_ok_and(|l| l == "mse");
    let frames = ctx.dataset.load_frames(&ctx.stream[0].frames)?;
    let shape = frames[0].shape;
    // OUT=linear or OUT=clip: the decoder's last layer (default: the sigmoid).
    let decoder_output =
        if std::env::var("OUT").is_ok_and(|o| o == "linear") { DecoderOutput::Linear } else { DecoderOutput::Sigmoid };
    let mut net = Gpl::new(&GplConfig { generative: true, decoder_output, ..GplConfig::default() }, shape, 0)?;
    let refs: Vec<&[f32]> = frames.iter().map(|f| f.data.as_slice()).collect();
    // LR=x: Adam's learning rate (default 3e-4, the learned methods').
    let lr: f32 = std::env::var("LR").ok().and_then(|s| s.parse().ok()).unwrap_or(3e-4);
    let mut adam = Adam::new(AdamConfig { lr, ..AdamConfig::default() }, &net.store);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let len = shape.len();
    let code_shape = [net.config.channels[2], shape.height / 4, shape.width / 4];
    let clen: usize = code_shape.iter().product();
    let report = |net: &Gpl, rng: &mut ChaCha8Rng, epoch: usize| {
        let n = 32.min(refs.len());
        let pick: Vec<&[f32]> = (0..n).map(|_| refs[below(rng, refs.len())]).collect();
        let z = net.codes(&pick);
        let decode = |codes: Vec<f32>, m: usize| {
            let mut g = Graph::new(false);
            let v = g.input(Tensor::new(&[m, code_shape[0], code_shape[1], code_shape[2]], codes));
            let x = net.decode(&mut g, v).expect("built with a decoder");
            g.value(x).data.clone()
        };
        let row = |i: usize| &z[i * clen..(i + 1) * clen];
        let mut mean = vec![0.0f32; clen];
        let mut square = vec![0.0f32; clen];
        for i in 0..n {
            for ((m, q), &v) in mean.iter_mut().zip(square.iter_mut()).zip(row(i)) {
                *m += v / n as f32;
                *q += v * v / n as f32;
            }
        }
        let midpoints: Vec<f32> = (0..n)
            .flat_map(|i| {
                let j = (i + 1 + i % (n - 1)) % n;
                row(i).iter().zip(row(j)).map(|(a, b)| 0.5 * (a + b)).collect::<Vec<_>>()
            })
            .collect();
        let marginals: Vec<f32> = (0..n * clen).map(|k| z[below(rng, n) * clen + k % clen]).collect();
        let gauss: Vec<f32> = (0..n * clen)
            .map(|k| {
                let (m, q) = (mean[k % clen], square[k % clen]);
                (m + (q - m * m).max(0.0).sqrt() * gaussian(rng)).max(0.0)
            })
            .collect();
        // The decoder's layers on the real codes: share of active ReLU units after its
        // first two convolutions, and the mean |logit| before the sigmoid (a dead layer
        // gives a code-independent image; large logits a saturated one).
        {
            let mut g = Graph::new(false);
            let h = g.input(Tensor::new(&[n, code_shape[0], code_shape[1], code_shape[2]], z.clone()));
            let [h1, h2, logits] = net.decoder_layers(&mut g, h).expect("built with a decoder");
            let v = &g.value(logits).data;
            let rows: Vec<&[f32]> = v.chunks(len).collect();
            println!(
                "  decoder: layer 1 active {:.3}, layer 2 active {:.3}, mean |logit| {:.2}, logit spread {:.4}",
                share(&g.value(h1).data, |x| x > 0.0),
                share(&g.value(h2).data, |x| x > 0.0),
                v.iter().map(|x| x.abs()).sum::<f32>() / v.len() as f32,
                pixel_spread(&rows).unwrap_or(0.0)
            );
        }
        let real_sat = share(&pick.concat(), saturated);
        println!(
            "epoch {epoch}: real frames saturated {real_sat:.3}, spread {:.4}",
            pixel_spread(&pick).unwrap_or(0.0)
        );
        for (name, codes, m) in [
            ("real codes", z.clone(), n),
            ("midpoints", midpoints, n),
            ("marginals", marginals, n),
            ("gaussian", gauss, n),
            ("mean code", mean.clone(), 1),
        ] {
            let x = decode(codes, m);
            let rows: Vec<&[f32]> = x.chunks(len).collect();
            let l1 = if name == "real codes" {
                format!(
                    ", L1 to the frames {:.4}",
                    x.iter().zip(pick.concat()).map(|(a, b)| (a - b).abs()).sum::<f32>() / x.len() as f32
                )
            } else {
                String::new()
            };
            println!(
                "  {name:<11} saturated {:.3}, spread {:.4}{l1}",
                share(&x, saturated),
                pixel_spread(&rows).unwrap_or(0.0)
            );
        }
    };
    report(&net, &mut rng, 0);
    for e in 1..=epochs {
        let mut order: Vec<usize> = (0..refs.len()).collect();
        for i in (1..order.len()).rev() {
            order.swap(i, below(&mut rng, i + 1));
        }
        for batch in order.chunks(30) {
            let rows: Vec<&[f32]> = batch.iter().map(|&i| refs[i]).collect();
            let mut g = Graph::new(true);
            let x = net.input(&mut g, &rows);
            let l = if mse {
                let z = net.encode(&mut g, x);
                let q = net.decode(&mut g, z)?;
                g.mse(q, x)
            } else {
                net.reconstruction_loss(&mut g, x)?
            };
            let grads = g.backward(l, net.store.len());
            adam.step(&mut net.store, &grads);
        }
        if e == 1 || e % 5 == 0 {
            report(&net, &mut rng, e);
        }
    }
    Ok(())
}
