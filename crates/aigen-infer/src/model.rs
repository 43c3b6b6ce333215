//! A trained model directory (`<run>/best`, `<run>/final`) ready to generate: the generator,
//! optionally its discriminator as a critic, the tokenizer, and the prompt settings it was
//! trained with (the `[prefix]` table of its `train_config.toml`). Loading needs nothing from
//! the training crate.
//!
//! Results never depend on how items are batched or sharded: greedy decoding and sampling run
//! by continuous batching (every operation row-wise; sampling draws from each item's own stream,
//! `mix(seed, item index, candidate)`), beam search in batches grouped by prompt length within
//! a fixed chunk.

use crate::chooser::{self, Chooser, TwoStage};
use crate::conditioning::{Conditioning, PrefixOptions, Setting, TrajectoryRef};
use crate::critic::{Critic, CriticPrompt};
use crate::error::{InferError, Result};
use crate::seed::mix;
use aigen_data::digest::sha256_file;
use aigen_data::export::GeneratedInstruction;
use aigen_data::sample::Trajectory;
use aigen_model::batch::{PrefixBatch, TextBatch, TrajectoryInput};
use aigen_model::continuous::{Item, Request, Schedule};
use aigen_model::decode::{DecodeOptions, Decoded, Strategy};
use aigen_model::device::InferDtype;
use aigen_model::discriminator::{Discriminator, Instruction};
use aigen_model::generator::Generator;
use aigen_model::model_dir;
use aigen_model::tokenize::{TextTokenizer, GPT2_END_OF_TEXT};
use std::path::Path;
use tch::{Device, Tensor};

/// The file of a model directory that records how it was trained.
pub const TRAIN_CONFIG: &str = "train_config.toml";
/// The training step a model directory was written at (`{"step": N}`).
pub const RUN_META: &str = "aigen_run.json";

/// Per item, the chosen instruction's tokens and its critic score (when asked for).
type Chosen = (Vec<Vec<i64>>, Vec<Option<f64>>);

/// A loaded model directory.
pub struct Model {
    pub generator: Generator,
    pub discriminator: Option<Discriminator>,
    pub tokenizer: TextTokenizer,
    /// The prompt settings the model was trained with.
    pub prefix: PrefixOptions,
    /// SHA-256 of the generator weights (provenance); for a two-stage speaker, of the
    /// weights and the chooser's counts together.
    pub weights_sha256: String,
    /// A two-stage benchmark speaker's chooser: the goal name it gives replaces whatever the
    /// input says about the target ([`chooser`]).
    pub chooser: Option<Chooser>,
    /// A trajectory–instruction critic that scores in place of the discriminator
    /// ([`Model::attach_critic`]).
    pub critic: Option<Critic>,
    /// Where the critic was read from (provenance).
    pub critic_dir: Option<std::path::PathBuf>,
    device: Device,
    dtype: InferDtype,
}

/// A `(B)` tensor of probabilities as numbers; `what` names the scorer in errors.
pub(crate) fn probabilities(p: &Tensor, what: &str) -> Result<Vec<f64>> {
    Vec::<f64>::try_from(
        p.to_kind(tch::Kind::Double)
            .to_device(Device::Cpu)
            .view([-1]),
    )
    .map_err(|e| InferError::Input(format!("{what} scores: {e}")))
}

/// Who scores candidates: the speaker's discriminator on its own prompts, or the attached
/// critic on the critic's prompts of the same trajectories.
struct Scorer<'a> {
    model: &'a Model,
    inputs: &'a [TrajectoryInput],
    critic_rows: Option<Vec<CriticPrompt>>,
}

impl Scorer<'_> {
    /// Scores of `tokens[j]` as the instruction of item `items[j]`.
    fn score(&self, items: &[usize], tokens: &[Vec<i64>]) -> Result<Vec<f64>> {
        match (&self.model.critic, &self.critic_rows) {
            (Some(critic), Some(rows)) => {
                let texts = tokens
                    .iter()
                    .map(|t| self.model.tokenizer.decode(t))
                    .collect::<std::result::Result<Vec<_>, _>>()?;
                let rows: Vec<_> = items.iter().map(|&i| &rows[i]).collect();
                critic.score_texts(&rows, &texts)
            }
            _ => {
                let inputs: Vec<TrajectoryInput> =
                    items.iter().map(|&i| self.inputs[i].clone()).collect();
                self.model.scores(&inputs, tokens)
            }
        }
    }
}

/// How to decode and what to do with the critic.
#[derive(Clone, Debug)]
pub struct GenerateOptions {
    pub decode: DecodeOptions,
    pub batch_size: usize,
    /// Score each instruction with the discriminator (`score` field).
    pub score: bool,
    /// Candidates per item, of which the one the discriminator rates highest is kept: this many
    /// samples (sampling), or the best this many of the beam's n-best list (beam search, at most
    /// the beam width). 1 = no reranking.
    pub candidates: usize,
    /// How much the generator's own judgement counts in reranking: a candidate's key is
    /// `ln(critic score) + lm_weight * its length-normalised log-probability` (the beam's
    /// ranking score; for a sample, its log-probability per token chosen, the EOS included
    /// unless the step limit stopped it). 0 = the critic alone; large = the generator's order,
    /// the critic breaking near-ties.
    pub lm_weight: f64,
    /// Choose among the candidates by minimum Bayes risk ([`mbr_choice`]) instead of by the
    /// critic: no discriminator needed (`score` still asks the critic for the chosen one's).
    pub mbr: bool,
}

/// Minimum-Bayes-risk selection (Kumar & Byrne, 2004; for sampled text, Freitag et al., 2022):
/// the candidate whose mean ROUGE-L F (coco's, on coco-caption tokens) against the other
/// candidates is highest, the first of equals. The samples stand in for the distribution of
/// instructions the generator believes in, so the choice is the one it is most sure of as a
/// whole, not the likeliest string: a rare garbled or looping sample agrees with nobody.
pub fn mbr_choice(texts: &[String]) -> usize {
    if texts.len() < 2 {
        return 0;
    }
    let tokens = aigen_metrics::tokenize::tokenize_call(texts);
    let n = tokens.len();
    let mut total = vec![0.0; n];
    for i in 0..n {
        for j in i + 1..n {
            // ROUGE-L F is not symmetric (beta weighs recall): both directions count.
            total[i] += aigen_metrics::rouge_l::pair_score(&tokens[i], &tokens[j]);
            total[j] += aigen_metrics::rouge_l::pair_score(&tokens[j], &tokens[i]);
        }
    }
    (1..n).fold(0, |best, c| if total[c] > total[best] { c } else { best })
}

/// Which candidate reranking keeps: the highest key (see [`GenerateOptions::lm_weight`]), the
/// first of equals. With no weight the key is the critic's score itself, not its logarithm, so
/// choices made before the weight existed keep their bits.
fn best_candidate(critic: &[f64], lm: &[f64], lm_weight: f64) -> usize {
    let key = |c: usize| {
        if lm_weight == 0.0 {
            critic[c]
        } else {
            critic[c].ln() + lm_weight * lm[c]
        }
    };
    (1..critic.len()).fold(0, |best, c| if key(c) > key(best) { c } else { best })
}

/// A sampled candidate's mean log-probability per token chosen: its tokens, and the EOS unless
/// the step limit stopped it first.
fn mean_log_prob(item: &Item, max_new_tokens: usize) -> f64 {
    let n = item.tokens.len();
    item.score / (if n == max_new_tokens { n } else { n + 1 }).max(1) as f64
}

/// The order greedy decoding and scoring take items in: by prompt size, then index, so groups
/// pad little; fixed for a chunk whatever the batch size.
fn by_prompt_size(inputs: &[TrajectoryInput]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..inputs.len()).collect();
    order.sort_by_key(|&i| (inputs[i].geometry.len() + inputs[i].object_tokens.len(), i));
    order
}

/// Greedy or sampled decoding of `inputs` by continuous batching over `slots` rows, the
/// decoding `aigen generate` runs, for any holder of a generator (the trainer's validation
/// too). Sampling gives item `i` `per_item` candidates, candidate `c` drawn from its own stream
/// `mix(seed, first_index + i, c)`; the result lists them item by item.
pub fn decode_inputs(
    generator: &Generator,
    inputs: &[TrajectoryInput],
    first_index: u64,
    decode: &DecodeOptions,
    slots: usize,
    per_item: usize,
) -> Result<Vec<Item>> {
    let config = &generator.config.prefix;
    let mut cand_inputs = Vec::with_capacity(inputs.len() * per_item);
    let mut requests = Vec::with_capacity(inputs.len() * per_item);
    for (i, input) in inputs.iter().enumerate() {
        for c in 0..per_item {
            cand_inputs.push(input.clone());
            requests.push(Request {
                prompt_len: input.prompt_len(config),
                seed: mix(decode.seed, &[first_index + i as u64, c as u64]),
                force_length: None,
            });
        }
    }
    if cand_inputs.is_empty() {
        return Ok(Vec::new());
    }
    let order = by_prompt_size(&cand_inputs);
    let (decoded, _) = generator.generate_continuous(
        &cand_inputs,
        &requests,
        &order,
        decode,
        &Schedule::continuous(slots.max(1)),
    )?;
    Ok(decoded)
}

/// Whether a known-goal prompt can name its target: false where an `objid` (with no
/// `obj_name` beside it) is not listed at the path's last viewpoint.
fn names_its_target(conditioning: &Conditioning, r: &TrajectoryRef) -> bool {
    let (Some(objects), Some(objid), None, Some(goal)) = (
        &conditioning.objects,
        r.objid.as_deref(),
        &r.obj_name,
        r.path.last(),
    ) else {
        return true;
    };
    conditioning.options.setting != Setting::KnownGoal
        || objects.object_name(r.scan, goal, objid).is_some()
}

/// The `[prefix]` table of a model directory's `train_config.toml`.
pub fn read_prefix_options(path: &Path) -> Result<PrefixOptions> {
    let bad = |message: String| InferError::ModelDir {
        path: path.to_owned(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let prefix = table
        .get("prefix")
        .cloned()
        .ok_or_else(|| bad("no [prefix] table".into()))?;
    prefix
        .try_into()
        .map_err(|e: toml::de::Error| bad(format!("[prefix]: {}", e.message())))
}

impl Model {
    /// Loads `<dir>` as written by training (generator, `discriminator/`, tokenizer, config).
    /// A tokenizer that does not belong to the generator (another vocabulary size or
    /// end-of-text id) is refused here, before any prompt is built with it.
    pub fn load(dir: &Path, device: Device, with_discriminator: bool) -> Result<Model> {
        if dir.join(chooser::TWO_STAGE).exists() {
            return Self::load_two_stage(dir, device, with_discriminator);
        }
        if !dir.join(model_dir::GENERATOR_CONFIG).exists()
            && dir.join(aigen_model::follower::FOLLOWER_CONFIG).exists()
        {
            return Err(InferError::ModelDir {
                path: dir.to_owned(),
                message: format!(
                    "this is a follower directory ({}), not a speaker's: instructions come from a \
                     speaker directory (models/reverie-speaker-known-goal, a training run's best/); \
                     a follower is run with `aigen follower run`",
                    aigen_model::follower::FOLLOWER_CONFIG
                ),
            });
        }
        let generator = model_dir::load_generator(dir, device)?;
        let tokenizer_path = dir.join(model_dir::TOKENIZER);
        let tokenizer = TextTokenizer::from_json(&tokenizer_path)?;
        let config = &generator.config;
        let eos = tokenizer.token_id(GPT2_END_OF_TEXT);
        if tokenizer.vocab_size() as i64 != config.gpt2.vocab_size
            || eos != Some(config.eos_token_id)
        {
            return Err(InferError::ModelDir {
                path: dir.to_owned(),
                message: format!(
                    "{} does not match the model: {} tokens with end-of-text id {}, the generator has {} with {} ({})",
                    model_dir::TOKENIZER,
                    tokenizer.vocab_size(),
                    eos.map_or("none".into(), |e| e.to_string()),
                    config.gpt2.vocab_size,
                    config.eos_token_id,
                    model_dir::GENERATOR_CONFIG,
                ),
            });
        }
        let prefix = read_prefix_options(&dir.join(TRAIN_CONFIG))?;
        let discriminator = if with_discriminator {
            let d = dir.join("discriminator");
            if !d.join(model_dir::WEIGHTS).exists() {
                return Err(InferError::ModelDir {
                    path: d,
                    message: "no discriminator in this model directory: scoring, a minimum \
                              score and reranking candidates need one (`--score`, `--min-score`, \
                              `--candidates` above 1); speakers trained by MLE alone have none"
                        .into(),
                });
            }
            Some(model_dir::load_discriminator(&d, device)?)
        } else {
            None
        };
        Ok(Model {
            weights_sha256: sha256_file(&dir.join(model_dir::WEIGHTS))?,
            generator,
            discriminator,
            tokenizer,
            prefix,
            chooser: None,
            critic: None,
            critic_dir: None,
            device,
            dtype: InferDtype::F32,
        })
    }

    /// A two-stage directory: `two_stage.json` names the known-goal speaker (relative to the
    /// directory), `chooser.json` holds the chooser.
    fn load_two_stage(dir: &Path, device: Device, with_discriminator: bool) -> Result<Model> {
        let spec_path = dir.join(chooser::TWO_STAGE);
        let bad = |path: &Path, message: String| InferError::ModelDir {
            path: path.to_owned(),
            message,
        };
        let text = std::fs::read_to_string(&spec_path)
            .map_err(|e| bad(&spec_path, format!("cannot read: {e}")))?;
        let spec: TwoStage =
            serde_json::from_str(&text).map_err(|e| bad(&spec_path, e.to_string()))?;
        let speaker_dir = dir.join(&spec.speaker);
        if speaker_dir.join(chooser::TWO_STAGE).exists() {
            return Err(bad(
                &spec_path,
                format!("speaker `{}` is itself a two-stage directory", spec.speaker),
            ));
        }
        let mut model = Self::load(&speaker_dir, device, with_discriminator)?;
        if model.prefix.setting != Setting::KnownGoal {
            return Err(bad(
                &spec_path,
                format!(
                    "speaker `{}` was trained in the `{}` setting: a two-stage speaker tells it the chosen goal, so it must be a known-goal speaker",
                    spec.speaker,
                    model.prefix.setting.name()
                ),
            ));
        }
        let chooser_path = dir.join(chooser::CHOOSER);
        model.chooser = Some(Chooser::load(&chooser_path)?);
        let counts = std::fs::read(&chooser_path)
            .map_err(|e| bad(&chooser_path, format!("cannot read: {e}")))?;
        model.weights_sha256 = aigen_data::digest::sha256_hex(
            format!(
                "{}:{}",
                model.weights_sha256,
                aigen_data::digest::sha256_hex(&counts)
            )
            .as_bytes(),
        );
        Ok(model)
    }

    /// The trajectory as the model's prompt sees it: a two-stage speaker drops what the input
    /// says about the target (the benchmark setting) and gives the chooser's name instead.
    pub fn trajectory_ref<'a>(
        &self,
        conditioning: &mut Conditioning,
        t: &'a Trajectory,
        context: &'a str,
    ) -> Result<TrajectoryRef<'a>> {
        let mut r = TrajectoryRef::of(t, context);
        let Some(chooser) = &self.chooser else {
            return Ok(r);
        };
        r.objid = None;
        let bin = chooser::final_heading_bin(conditioning, &t.scan, &t.path, t.heading, context)?;
        let objects = conditioning.objects.as_ref().ok_or_else(|| {
            InferError::Input(format!(
                "{context}: a two-stage speaker chooses among the final panorama's objects: give the object boxes (--bboxes or --data-root)"
            ))
        })?;
        let goal = t.path.last().ok_or_else(|| {
            InferError::Input(format!("{context}: the trajectory has no viewpoints"))
        })?;
        r.obj_name = chooser.choose(&chooser::candidates(objects, &t.scan, goal, bin));
        Ok(r)
    }

    /// Casts the generator (weights, hence prompts and KV cache) to `dtype`; the discriminator
    /// stays f32, so scores do not change with it.
    /// Scores with the critic directory `dir` instead of the discriminator (`--critic`): its
    /// weights join the model's digest, so a job's provenance and fingerprint name it.
    pub fn attach_critic(&mut self, dir: &Path) -> Result<()> {
        let critic = Critic::load(dir, self.device)?;
        self.weights_sha256 = aigen_data::digest::sha256_hex(
            format!(
                "{}:critic:{}",
                self.weights_sha256,
                sha256_file(&dir.join(model_dir::WEIGHTS))?
            )
            .as_bytes(),
        );
        self.critic = Some(critic);
        self.critic_dir = Some(dir.to_owned());
        Ok(())
    }

    pub fn set_dtype(&mut self, dtype: InferDtype) {
        if dtype == self.dtype {
            return;
        }
        match dtype {
            InferDtype::F32 => self.generator.vs.float(),
            InferDtype::Bf16 => self.generator.vs.bfloat16(),
        }
        self.dtype = dtype;
    }

    pub fn dtype(&self) -> InferDtype {
        self.dtype
    }

    /// The prompt of each trajectory.
    pub fn inputs(
        &self,
        conditioning: &mut Conditioning,
        items: &[Trajectory],
        context: &str,
    ) -> Result<Vec<TrajectoryInput>> {
        let mut untargeted = Vec::new();
        let inputs = items
            .iter()
            .map(|t| {
                let ctx = format!("{context} trajectory {}", t.id);
                let r = self.trajectory_ref(conditioning, t, &ctx)?;
                if !names_its_target(conditioning, &r) {
                    untargeted.push(t.id.as_str());
                }
                conditioning.input(&r, &self.tokenizer)
            })
            .collect::<Result<Vec<_>>>()?;
        // Human annotations have a few (data_v2 train: 27 of 4,071 paths): said, not refused.
        // A JSON-lines input with such an `objid` is refused when it is read.
        if let Some(first) = untargeted.first() {
            tracing::warn!(
                "{context}: {} of {} trajectories name an `objid` the object table does not list \
                 at their last viewpoint (first: {first}); their known-goal prompts name no target",
                untargeted.len(),
                items.len()
            );
        }
        Ok(inputs)
    }

    fn decode(&self, inputs: &[TrajectoryInput], options: &DecodeOptions) -> Result<Decoded> {
        let vocab = self.generator.config.gpt2.vocab_size;
        let prefix =
            PrefixBatch::new(inputs, &self.generator.config.prefix, vocab)?.to_device(self.device);
        Ok(self.generator.generate(&prefix, options)?)
    }

    /// Discriminator probabilities that each instruction is real for its trajectory.
    pub fn scores(&self, inputs: &[TrajectoryInput], tokens: &[Vec<i64>]) -> Result<Vec<f64>> {
        let d = self
            .discriminator
            .as_ref()
            .ok_or_else(|| InferError::Input("scoring needs the model's discriminator".into()))?;
        let _guard = tch::no_grad_guard();
        let vocab = self.generator.config.gpt2.vocab_size;
        let eos = self.generator.config.eos_token_id;
        let prefix = PrefixBatch::new(inputs, &d.config.prefix, vocab)?.to_device(self.device);
        let text = TextBatch::new(tokens, eos, vocab, usize::MAX, self.device)?;
        let p = d.probability(
            &prefix,
            Instruction::Ids {
                ids: &text.targets,
                mask: &text.mask,
            },
            false,
        )?;
        let scores = probabilities(&p, "discriminator")?;
        if scores.len() != tokens.len() {
            return Err(InferError::Input(format!(
                "the discriminator gave {} scores for {} instructions",
                scores.len(),
                tokens.len()
            )));
        }
        Ok(scores)
    }

    /// The instruction `tokens` spell, as `generate` writes it.
    fn text(&self, tokens: &[i64]) -> Result<String> {
        Ok(self.tokenizer.decode(tokens)?.trim().to_owned())
    }

    /// [`Self::text`] of each candidate.
    fn texts(&self, tokens: &[Vec<i64>]) -> Result<Vec<String>> {
        tokens.iter().map(|t| self.text(t)).collect()
    }

    /// Greedy decoding and sampling by continuous batching (`batch_size` rows at a time).
    /// Sampling candidate `c` of item `i` draws from its own stream `mix(seed, i, c)`, so
    /// results do not depend on the batch size, the chunking or the sharding.
    fn generate_slots(
        &self,
        inputs: &[TrajectoryInput],
        first_index: u64,
        options: &GenerateOptions,
        scorer: &Scorer,
    ) -> Result<Chosen> {
        let sampling = matches!(options.decode.strategy, Strategy::Sample { .. });
        let per_item = if sampling {
            options.candidates.max(1)
        } else {
            1
        };
        let decoded = decode_inputs(
            &self.generator,
            inputs,
            first_index,
            &options.decode,
            options.batch_size,
            per_item,
        )?;
        let mut tokens = Vec::with_capacity(inputs.len());
        let mut scores = vec![None; inputs.len()];
        if !sampling {
            tokens.extend(decoded.into_iter().map(|d| d.tokens));
            if options.score {
                // Scored in the groups of the static decoder (so scores keep their bits).
                for group in by_prompt_size(inputs).chunks(options.batch_size.max(1)) {
                    let gt: Vec<Vec<i64>> = group.iter().map(|&i| tokens[i].clone()).collect();
                    for (&i, s) in group.iter().zip(scorer.score(group, &gt)?) {
                        scores[i] = Some(s);
                    }
                }
            }
            return Ok((tokens, scores));
        }
        let critic = (options.candidates > 1 && !options.mbr) || options.score;
        for (i, cands) in decoded.chunks(per_item).enumerate() {
            // An item's candidates are scored in one call (the same group whatever the batch
            // size, so the choice does not depend on it).
            let cand_tokens: Vec<Vec<i64>> = cands.iter().map(|c| c.tokens.clone()).collect();
            let cand_scores = if critic {
                scorer.score(&vec![i; cands.len()], &cand_tokens)?
            } else {
                vec![0.0; cands.len()]
            };
            let lms: Vec<f64> = cands
                .iter()
                .map(|c| mean_log_prob(c, options.decode.max_new_tokens))
                .collect();
            let c = if options.mbr {
                mbr_choice(&self.texts(&cand_tokens)?)
            } else {
                best_candidate(&cand_scores, &lms, options.lm_weight)
            };
            tokens.push(cand_tokens[c].clone());
            if critic {
                scores[i] = Some(cand_scores[c]);
            }
        }
        Ok((tokens, scores))
    }

    /// Beam search in batches of `batch_size` items (finished items leave their batch),
    /// reranked by the critic when asked.
    fn generate_beam(
        &self,
        inputs: &[TrajectoryInput],
        options: &GenerateOptions,
        scorer: &Scorer,
    ) -> Result<Chosen> {
        let mut tokens: Vec<Vec<i64>> = vec![Vec::new(); inputs.len()];
        let mut scores: Vec<Option<f64>> = vec![None; inputs.len()];
        for batch in by_prompt_size(inputs).chunks(options.batch_size.max(1)) {
            let batch_inputs: Vec<TrajectoryInput> =
                batch.iter().map(|&i| inputs[i].clone()).collect();
            let decoded = self.decode(&batch_inputs, &options.decode)?;
            if options.candidates > 1 {
                // Rerank each row's n-best list by the critic; ties keep beam order.
                let (mut rows, mut cands, mut cand_items, mut lms) =
                    (Vec::new(), Vec::new(), Vec::new(), Vec::new());
                for (k, list) in decoded.nbest.iter().enumerate() {
                    let start = cands.len();
                    for (lm, t) in list.iter().take(options.candidates) {
                        cands.push(t.clone());
                        cand_items.push(batch[k]);
                        lms.push(*lm);
                    }
                    rows.push(start..cands.len());
                }
                let critic = !options.mbr || options.score;
                let s = if critic {
                    scorer.score(&cand_items, &cands)?
                } else {
                    vec![0.0; cands.len()]
                };
                for (row, &i) in rows.into_iter().zip(batch) {
                    let c = row.start
                        + if options.mbr {
                            mbr_choice(&self.texts(&cands[row.clone()])?)
                        } else {
                            best_candidate(&s[row.clone()], &lms[row.clone()], options.lm_weight)
                        };
                    tokens[i] = cands[c].clone();
                    scores[i] = critic.then_some(s[c]);
                }
                continue;
            }
            let batch_scores = if options.score {
                Some(scorer.score(batch, &decoded.tokens)?)
            } else {
                None
            };
            for (k, &i) in batch.iter().enumerate() {
                tokens[i] = decoded.tokens[k].clone();
                scores[i] = batch_scores.as_ref().map(|s| s[k]);
            }
        }
        Ok((tokens, scores))
    }

    /// Generates one instruction per trajectory. `first_index` is the global index of
    /// `items[0]` (it seeds sampling).
    pub fn generate(
        &self,
        conditioning: &mut Conditioning,
        items: &[Trajectory],
        first_index: u64,
        options: &GenerateOptions,
        context: &str,
    ) -> Result<Vec<GeneratedInstruction>> {
        if options.candidates > 1 && options.decode.strategy == Strategy::Greedy {
            return Err(InferError::setting(
                "candidates",
                "more than 1: reranking needs sampling or beam search (greedy gives one answer)",
            ));
        }
        let inputs = self.inputs(conditioning, items, context)?;
        let scoring = options.score || (options.candidates > 1 && !options.mbr);
        let critic_rows = match &self.critic {
            Some(critic) if scoring => {
                let contexts: Vec<String> = items
                    .iter()
                    .map(|t| format!("{context} trajectory {}", t.id))
                    .collect();
                let refs = items
                    .iter()
                    .zip(&contexts)
                    .map(|(t, ctx)| self.trajectory_ref(conditioning, t, ctx))
                    .collect::<Result<Vec<_>>>()?;
                Some(critic.rows_for(conditioning, &refs)?)
            }
            _ => None,
        };
        let scorer = Scorer {
            model: self,
            inputs: &inputs,
            critic_rows,
        };
        let (tokens, scores) = match options.decode.strategy {
            Strategy::Beam { .. } => self.generate_beam(&inputs, options, &scorer)?,
            _ => self.generate_slots(&inputs, first_index, options, &scorer)?,
        };
        items
            .iter()
            .zip(tokens)
            .zip(scores)
            .map(|((t, tok), score)| {
                Ok(GeneratedInstruction {
                    id: t.id.clone(),
                    scan: t.scan.clone(),
                    path: t.path.clone(),
                    heading: t.heading,
                    objid: t.objid.clone(),
                    pos_vps: t.pos_vps.clone(),
                    instruction: self.text(&tok)?,
                    score,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The consensus candidate wins; a lone garbled one never does; equals keep the first; one
    /// candidate is its own choice.
    #[test]
    fn mbr_keeps_the_candidate_most_like_the_others() {
        let t = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let texts = t(&[
            "Turn on the tapapapap",
            "Go to the kitchen and bring me the cup",
            "Go to the kitchen and clean the cup",
            "Go to the bedroom and bring me the cup",
        ]);
        assert_eq!(mbr_choice(&texts), 1);
        assert_eq!(mbr_choice(&t(&["a b", "c d", "a b", "c d"])), 0);
        assert_eq!(mbr_choice(&t(&["only"])), 0);
        assert_eq!(mbr_choice(&[]), 0);
    }

    #[test]
    fn reranking_weighs_the_critic_against_the_generator() {
        let (critic, lm) = ([0.9, 0.5, 0.9], [-2.0, -0.1, -1.0]);
        // The critic alone: its favourite, the first of equals.
        assert_eq!(best_candidate(&critic, &lm, 0.0), 0);
        // A little weight breaks the critic's tie by the generator; a lot follows the generator.
        assert_eq!(best_candidate(&critic, &lm, 0.1), 2);
        assert_eq!(best_candidate(&critic, &lm, 100.0), 1);
        assert_eq!(best_candidate(&[0.3], &[-1.0], 5.0), 0);
    }

    #[test]
    fn a_sample_is_normalised_by_the_tokens_it_chose() {
        let ended = Item {
            tokens: vec![5, 6, 7],
            score: -2.0,
        };
        // Three tokens and the EOS.
        assert_eq!(mean_log_prob(&ended, 60), -0.5);
        // Stopped by the step limit: no EOS was chosen.
        assert_eq!(mean_log_prob(&ended, 3), -2.0 / 3.0);
        let empty = Item {
            tokens: vec![],
            score: -0.25,
        };
        assert_eq!(mean_log_prob(&empty, 60), -0.25);
    }
}
