//! One batch of episodes walked by the follower: per decision, the candidates of every row
//! still walking are gathered from the environment, scored, labelled with the teacher's
//! choice (the next hop of a shortest path from where the row *is*), and one is taken: the
//! teacher's (teacher forcing), the follower's own (student forcing: sampled or argmax), or
//! the argmax without labels (inference). At the end each row points at one object.

use super::env::{angle_features, shared, stop_features, NavEnv, Viewpoint};
use super::items::FollowItem;
use crate::error::{InferError, Result};
use aigen_model::decode::Strategy;
use aigen_model::follower::{select_rows, Bag, Follower, Seen, ANGLE_FEATURES};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

/// What a student-forced row walks: its own sampled or most likely action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feedback {
    /// Sample the student's action from its policy (EnvDrop's `sample`).
    Sample,
    /// Take the student's most likely action.
    Argmax,
}

/// How the walking row chooses its next move.
pub enum Policy<'r> {
    Teacher,
    /// The rows from `teacher_rows` on walk their own actions; the first ones keep walking
    /// the shortest path, which keeps the STOP decision anchored where the student wanders.
    Student {
        feedback: Feedback,
        rng: &'r mut ChaCha8Rng,
        teacher_rows: usize,
    },
    Greedy,
}

/// A walked batch.
pub struct Walked {
    /// `nav + grounding_weight * ground`, when losses were asked for.
    pub loss: Option<Tensor>,
    pub nav_loss: f64,
    pub ground_loss: f64,
    /// Share of decisions whose argmax equals the teacher's choice (0 without labels).
    pub accuracy: f64,
    pub decisions: usize,
    /// Per row: `(node, heading)` from the start to the stop.
    pub paths: Vec<Vec<(usize, f64)>>,
    /// Per row: the object pointed at, when grounding and objects are there.
    pub objects: Vec<Option<String>>,
}

/// What a rollout computes besides the walk.
pub struct RolloutOptions {
    /// Build the loss graph (training); needs every item's goal.
    pub losses: bool,
    /// Point at an object at the stop (REVERIE).
    pub grounding: bool,
    pub grounding_weight: f64,
    pub train: bool,
}

fn i64_tensor(v: &[i64], shape: &[i64], device: Device) -> Tensor {
    Tensor::from_slice(v).view(shape).to_device(device)
}

fn f32_tensor(v: &[f32], shape: &[i64], device: Device) -> Tensor {
    Tensor::from_slice(v).view(shape).to_device(device)
}

/// One thing seen: its angle features, names from here, names at it (lookahead), image.
type Entry<'a> = (
    [f32; ANGLE_FEATURES],
    &'a [i64],
    Option<&'a [i64]>,
    Option<Vec<f32>>,
);

fn bag(ids: Vec<i64>, offsets: Vec<i64>, device: Device) -> Bag {
    Bag {
        ids: Tensor::from_slice(&ids).to_device(device),
        offsets: Tensor::from_slice(&offsets).to_device(device),
    }
}

/// Batches things seen from viewpoints, row `r` holding `rows[r]` (padded to the longest row).
fn batch_seen(rows: &[Vec<Entry>], lookahead: bool, image_width: usize, device: Device) -> Seen {
    let b = rows.len();
    let n = rows.iter().map(Vec::len).max().unwrap_or(0).max(1);
    let mut angles = vec![0f32; b * n * ANGLE_FEATURES];
    let (mut ids, mut offsets) = (Vec::new(), Vec::with_capacity(b * n));
    let (mut ahead_ids, mut ahead_offsets) = (Vec::new(), Vec::with_capacity(b * n));
    let mut valid = vec![false; b * n];
    let mut images = vec![
        0f32;
        if image_width > 0 {
            b * n * image_width
        } else {
            0
        }
    ];
    for (r, entries) in rows.iter().enumerate() {
        for j in 0..n {
            let at = r * n + j;
            offsets.push(ids.len() as i64);
            ahead_offsets.push(ahead_ids.len() as i64);
            let Some((a, here, ahead, img)) = entries.get(j) else {
                continue;
            };
            angles[at * ANGLE_FEATURES..(at + 1) * ANGLE_FEATURES].copy_from_slice(a);
            ids.extend_from_slice(here);
            if let Some(ahead) = ahead {
                ahead_ids.extend_from_slice(ahead);
            }
            valid[at] = true;
            if let Some(img) = img {
                images[at * image_width..(at + 1) * image_width].copy_from_slice(img);
            }
        }
    }
    let (b, n) = (b as i64, n as i64);
    Seen {
        angles: f32_tensor(&angles, &[b, n, ANGLE_FEATURES as i64], device),
        names: bag(ids, offsets, device),
        ahead: lookahead.then(|| bag(ahead_ids, ahead_offsets, device)),
        valid: Tensor::from_slice(&valid).view([b, n]).to_device(device),
        images: (image_width > 0).then(|| f32_tensor(&images, &[b, n, image_width as i64], device)),
    }
}

/// Image rows for a viewpoint's choices: STOP = the panorama's mean, a neighbour = its view.
fn view_images(
    env: &NavEnv,
    scan: &str,
    vp: &aigen_data::ViewpointId,
    vpinfo: &Viewpoint,
) -> Result<Vec<Vec<f32>>> {
    let store = env.features.as_ref().ok_or_else(|| {
        InferError::Input("the follower reads images but no feature file is open".into())
    })?;
    let f = store.get(&aigen_data::ScanId(scan.to_owned()), vp)?;
    let dim = f.dim();
    let mut mean = vec![0f32; dim];
    for v in 0..36 {
        for (m, x) in mean.iter_mut().zip(f.view(v).unwrap_or(&[])) {
            *m += x / 36.0;
        }
    }
    let mut out = vec![mean];
    for c in &vpinfo.candidates {
        out.push(f.view(c.view).unwrap_or(&[]).to_vec());
    }
    Ok(out)
}

fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = i;
        }
    }
    best
}

/// Walks `items` from their starts: observe the candidates of every row still walking, score
/// them, choose a move by the policy, advance; at the end, point at an object.
pub fn rollout(
    follower: &Follower,
    env: &NavEnv,
    items: &[&FollowItem],
    mut policy: Policy,
    options: &RolloutOptions,
) -> Result<Walked> {
    let mut walk = Walk::start(follower, env, items, options)?;
    for t in 0..follower.config.max_steps as usize {
        let active: Vec<usize> = (0..items.len()).filter(|&r| !walk.done[r]).collect();
        if active.is_empty() {
            break;
        }
        walk.decide(t, &active, &mut policy)?;
    }
    walk.finish()
}

/// A batch being walked: the encoded instructions, the recurrent state and where each row is.
struct Walk<'a> {
    follower: &'a Follower,
    env: &'a NavEnv,
    items: &'a [&'a FollowItem],
    options: &'a RolloutOptions,
    device: Device,
    enc: aigen_model::follower::Encoded,
    state: Tensor,
    prev: Tensor,
    reading: Tensor,
    scans: Vec<&'a super::env::ScanEnv>,
    node: Vec<usize>,
    heading: Vec<f64>,
    done: Vec<bool>,
    paths: Vec<Vec<(usize, f64)>>,
    nav_terms: Vec<Tensor>,
    decisions: usize,
    correct: usize,
}

impl<'a> Walk<'a> {
    /// Encodes the (right-padded) instructions and puts every row at its start.
    fn start(
        follower: &'a Follower,
        env: &'a NavEnv,
        items: &'a [&'a FollowItem],
        options: &'a RolloutOptions,
    ) -> Result<Self> {
        let device = follower.device();
        let b = items.len();
        let l = items
            .iter()
            .map(|i| i.tokens.len())
            .max()
            .unwrap_or(1)
            .max(1);
        let mut ids = vec![0i64; b * l];
        let mut mask = vec![0i64; b * l];
        for (r, it) in items.iter().enumerate() {
            for (t, &id) in it.tokens.iter().enumerate() {
                ids[r * l + t] = id;
                mask[r * l + t] = 1;
            }
        }
        let shape = [b as i64, l as i64];
        let enc = follower.encode(
            &i64_tensor(&ids, &shape, device),
            &i64_tensor(&mask, &shape, device),
            options.train,
        )?;
        let (state, prev) = follower.initial(&enc);
        let reading = state.zeros_like();
        let scans = items
            .iter()
            .map(|it| env.scan(&it.scan, &it.instr_id))
            .collect::<Result<_>>()?;
        let node: Vec<usize> = items.iter().map(|i| i.start).collect();
        let heading: Vec<f64> = items.iter().map(|i| i.heading).collect();
        let paths = (0..b).map(|r| vec![(node[r], heading[r])]).collect();
        Ok(Walk {
            follower,
            env,
            items,
            options,
            device,
            enc,
            state,
            prev,
            reading,
            scans,
            node,
            heading,
            done: vec![false; b],
            paths,
            nav_terms: Vec::new(),
            decisions: 0,
            correct: 0,
        })
    }

    /// What row `r` sees where it stands (STOP first, then each neighbour) and, when its goal
    /// is known, the teacher's choice: the next hop of a shortest path from there.
    fn observe(&self, r: usize) -> Result<(Vec<Entry<'a>>, Option<i64>)> {
        let (it, scan) = (self.items[r], self.scans[r]);
        let vp = &scan.viewpoints[self.node[r]];
        let images = if self.follower.config.image_width > 0 {
            let id = &scan.graph.nodes()[self.node[r]].id;
            Some(view_images(self.env, &it.scan, id, vp)?)
        } else {
            None
        };
        let mut entries = Vec::with_capacity(1 + vp.candidates.len());
        let empty: &[i64] = &[];
        entries.push((
            stop_features(shared(&it.words, &vp.panorama_words)),
            vp.panorama.as_slice(),
            Some(empty),
            images.as_ref().map(|i| i[0].clone()),
        ));
        for (j, c) in vp.candidates.iter().enumerate() {
            entries.push((
                angle_features(
                    self.heading[r],
                    c.heading,
                    c.elevation,
                    c.distance_m,
                    [
                        shared(&it.words, &c.words),
                        shared(&it.words, &scan.viewpoints[c.node].panorama_words),
                    ],
                ),
                c.names.as_slice(),
                Some(scan.viewpoints[c.node].panorama.as_slice()),
                images.as_ref().map(|i| i[j + 1].clone()),
            ));
        }
        let label = match it.goal {
            None => None,
            Some(goal) => {
                Some(match self
                    .env
                    .next_hop(&it.scan, self.node[r], goal, &it.instr_id)?
                {
                    None => 0,
                    Some(n) => {
                        1 + vp
                            .candidates
                            .iter()
                            .position(|c| c.node == n)
                            .expect("next hop is a neighbour")
                    }
                } as i64)
            }
        };
        Ok((entries, label))
    }

    /// One decision of the `active` rows at step `t`: observe, score, choose, advance.
    fn decide(&mut self, t: usize, active: &[usize], policy: &mut Policy) -> Result<()> {
        let device = self.device;
        let mut rows = Vec::with_capacity(active.len());
        let mut targets: Vec<i64> = Vec::with_capacity(active.len());
        for &r in active {
            let (entries, label) = self.observe(r)?;
            rows.push(entries);
            targets.extend(label);
        }
        let labelled = targets.len() == active.len();
        if self.options.losses && !labelled {
            return Err(InferError::Input("training needs every item's goal".into()));
        }
        let config = &self.follower.config;
        let seen = batch_seen(&rows, config.lookahead, config.image_width as usize, device);
        let idx = Tensor::from_slice(&active.iter().map(|&r| r as i64).collect::<Vec<_>>())
            .to_device(device);
        let enc_a = select_rows(&self.enc, &idx);
        let steps = Tensor::full([active.len() as i64], t as i64, (Kind::Int64, device));
        let out = self.follower.step(
            &enc_a,
            &self.state.index_select(0, &idx),
            &self.prev.index_select(0, &idx),
            &steps,
            &seen,
            self.options.train,
        )?;
        if self.options.losses {
            let target_t = Tensor::from_slice(&targets).to_device(device);
            let logp = out.logits.log_softmax(-1, Kind::Float);
            let nll = -logp.gather(1, &target_t.unsqueeze(1), false).squeeze_dim(1);
            self.nav_terms.push(nll.sum(Kind::Float));
        }
        let c = out.logits.size()[1] as usize;
        let logits: Vec<f32> = Vec::try_from(
            out.logits
                .detach()
                .to_device(Device::Cpu)
                .to_kind(Kind::Float)
                .flatten(0, -1),
        )
        .map_err(InferError::torch("follower logits"))?;
        let greedy: Vec<usize> = (0..active.len())
            .map(|i| argmax(&logits[i * c..(i + 1) * c]))
            .collect();
        if labelled {
            self.decisions += active.len();
            self.correct += greedy
                .iter()
                .zip(&targets)
                .filter(|(g, t)| **g as i64 == **t)
                .count();
        }
        let actions = choose(policy, active, &targets, greedy, &out.logits)?;
        let act = Tensor::from_slice(&actions.iter().map(|&a| a as i64).collect::<Vec<_>>())
            .to_device(device);
        let h = config.hidden;
        let chosen = out
            .candidates
            .gather(1, &act.view([-1, 1, 1]).expand([-1, 1, h], false), false)
            .squeeze_dim(1);
        self.state = self.state.index_copy(0, &idx, &out.state);
        self.prev = self.prev.index_copy(0, &idx, &chosen);
        self.reading = self.reading.index_copy(0, &idx, &out.reading);
        for (i, &r) in active.iter().enumerate() {
            if actions[i] == 0 {
                self.done[r] = true;
                continue;
            }
            let cand = &self.scans[r].viewpoints[self.node[r]].candidates[actions[i] - 1];
            self.node[r] = cand.node;
            self.heading[r] = cand.heading;
            self.paths[r].push((self.node[r], self.heading[r]));
        }
        Ok(())
    }

    /// Points each row at an object where it stopped (grounding), then the losses.
    fn finish(self) -> Result<Walked> {
        let (objects, ground_terms) = if self.options.grounding {
            self.ground()?
        } else {
            (vec![None; self.items.len()], Vec::new())
        };
        let decisions = self.decisions;
        let mut walked = Walked {
            loss: None,
            nav_loss: 0.0,
            ground_loss: 0.0,
            accuracy: if decisions > 0 {
                self.correct as f64 / decisions as f64
            } else {
                0.0
            },
            decisions,
            paths: self.paths,
            objects,
        };
        if self.options.losses && decisions > 0 {
            let nav = Tensor::stack(&self.nav_terms, 0).sum(Kind::Float) / decisions as f64;
            walked.nav_loss = nav.double_value(&[]);
            let mut loss = nav;
            if !ground_terms.is_empty() {
                let g = Tensor::stack(&ground_terms, 0).mean(Kind::Float);
                walked.ground_loss = g.double_value(&[]);
                loss += g * self.options.grounding_weight;
            }
            walked.loss = Some(loss);
        }
        Ok(walked)
    }

    /// The object each row points at where it stopped, and the grounding loss terms.
    fn ground(&self) -> Result<(Vec<Option<String>>, Vec<Tensor>)> {
        let b = self.items.len();
        let mut objects: Vec<Option<String>> = vec![None; b];
        let mut ground_terms: Vec<Tensor> = Vec::new();
        let rows: Vec<Vec<Entry>> = (0..b)
            .map(|r| {
                self.scans[r].viewpoints[self.node[r]]
                    .objects
                    .iter()
                    .map(|o| {
                        (
                            angle_features(
                                self.heading[r],
                                o.heading,
                                o.elevation,
                                0.0,
                                [shared(&self.items[r].words, &o.words), 0],
                            ),
                            o.names.as_slice(),
                            None,
                            None,
                        )
                    })
                    .collect()
            })
            .collect();
        if rows.iter().all(|r| r.is_empty()) {
            return Ok((objects, ground_terms));
        }
        let seen = batch_seen(&rows, false, 0, self.device);
        let logits = self
            .follower
            .ground(&self.enc, &self.reading, &seen, self.options.train)?;
        let o = logits.size()[1] as usize;
        let flat: Vec<f32> = Vec::try_from(logits.detach().to_device(Device::Cpu).flatten(0, -1))
            .map_err(InferError::torch("grounding logits"))?;
        let logp = self
            .options
            .losses
            .then(|| logits.log_softmax(-1, Kind::Float));
        for r in 0..b {
            let objs = &self.scans[r].viewpoints[self.node[r]].objects;
            if objs.is_empty() {
                continue;
            }
            objects[r] = Some(
                objs[argmax(&flat[r * o..r * o + objs.len()])]
                    .obj_id
                    .clone(),
            );
            if let (Some(lp), Some(target)) = (&logp, &self.items[r].target) {
                if let Some(j) = objs.iter().position(|x| &x.obj_id == target) {
                    ground_terms.push(-lp.get(r as i64).get(j as i64));
                }
            }
        }
        Ok((objects, ground_terms))
    }
}

/// The moves the policy takes: the teacher's, the argmax, or a draw from the softmax
/// ([`aigen_model::decode::choose`], one uniform per row); a student's first `teacher_rows`
/// rows keep the teacher's.
fn choose(
    policy: &mut Policy,
    active: &[usize],
    targets: &[i64],
    greedy: Vec<usize>,
    logits: &Tensor,
) -> Result<Vec<usize>> {
    let mut actions: Vec<usize> = match policy {
        Policy::Teacher => targets.iter().map(|&t| t as usize).collect(),
        Policy::Greedy
        | Policy::Student {
            feedback: Feedback::Argmax,
            ..
        } => greedy,
        Policy::Student {
            feedback: Feedback::Sample,
            rng,
            ..
        } => {
            // One uniform per row (drawn as f32, the stream the follower has always used),
            // through the speaker's sampler: inverse CDF over the softmax.
            let u: Vec<f64> = (0..active.len()).map(|_| rng.gen::<f32>() as f64).collect();
            let sample = Strategy::Sample {
                temperature: 1.0,
                top_k: 0,
                top_p: 1.0,
            };
            let (ids, _) = aigen_model::decode::choose(&logits.detach(), &sample, &u);
            ids.into_iter().map(|i| i as usize).collect()
        }
    };
    if let Policy::Student { teacher_rows, .. } = policy {
        for (i, &r) in active.iter().enumerate() {
            if r < *teacher_rows {
                actions[i] = targets[i] as usize;
            }
        }
    }
    Ok(actions)
}
