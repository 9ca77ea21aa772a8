//! The built-in MLP policy's networks: the motion networks, whose mean gives every action
//! entry, and optionally a gripper network that gives the gripper's entry alone while blind
//! to the gripper's measured opening.
//!
//! Why two: the motion must read whether the fingers are closed (just above the cube the
//! expert descends open and lifts closed, and a policy that cannot tell the two stalls
//! there), while a gripper command that reads the gripper's own state copies it ("open, so
//! keep it open") and never closes: behaviour cloning's copycat problem. The gripper network
//! reads the same inputs with the opening held at its training mean, so it closes where the
//! tool is, not because it is closing already.

use tandem_command::Action;
use tandem_monitor::mlp::{Ensemble, Mlp, MlpError};

/// A fitted MLP policy's networks, one safetensors file: the motion networks first, then the
/// gripper network where there is one.
#[derive(Clone, Debug)]
pub struct Networks {
    /// The networks averaged for every entry (the gripper's too, without a gripper network).
    motion: Ensemble,
    /// The network the gripper's entry comes from, and the input it reads at its mean (0,
    /// normalised): the gripper's measured opening.
    gripper: Option<(Mlp, usize)>,
}

impl Networks {
    /// The `motion` ensemble, and a `gripper` network with the input it is blind to.
    pub fn new(motion: Ensemble, gripper: Option<(Mlp, usize)>) -> Self {
        Self { motion, gripper }
    }

    /// The motion networks.
    pub fn motion(&self) -> &Ensemble {
        &self.motion
    }

    /// The gripper network and the input it reads at its mean, if there is one.
    pub fn gripper(&self) -> Option<&(Mlp, usize)> {
        self.gripper.as_ref()
    }

    /// The policy's raw (normalised) action row for one normalised input row.
    ///
    /// # Panics
    /// If `x` is not as long as the networks' inputs.
    pub fn forward_one(&self, x: &[f32]) -> Vec<f32> {
        let mut row = self.motion.forward_one(x);
        if let Some((mlp, blind)) = &self.gripper {
            let mut blinded = x.to_vec();
            if let Some(v) = blinded.get_mut(*blind) {
                *v = 0.0;
            }
            row[Action::GRIPPER] = mlp.forward_one(&blinded)[Action::GRIPPER];
        }
        row
    }

    /// The networks as one safetensors file's bytes (as [`Ensemble::to_bytes`] names them,
    /// the gripper network last).
    pub fn to_bytes(&self) -> Result<Vec<u8>, MlpError> {
        let mut all = self.motion.members().to_vec();
        all.extend(self.gripper.iter().map(|(mlp, _)| mlp.clone()));
        Ensemble::new(all).to_bytes()
    }

    /// The `members` motion networks in `bytes`, then, with `gripper_blind_to` (the input
    /// the gripper network reads at its mean), the gripper network; refused as
    /// [`Ensemble::from_bytes`] refuses.
    pub fn from_bytes(
        bytes: &[u8],
        members: usize,
        gripper_blind_to: Option<usize>,
        inputs: usize,
        hidden: &[usize],
        outputs: usize,
    ) -> Result<Self, MlpError> {
        if members == 0 {
            return Err(MlpError::NoMembers);
        }
        let count = members + usize::from(gripper_blind_to.is_some());
        let all = Ensemble::from_bytes(bytes, count, inputs, hidden, outputs)?;
        let mut all = all.members().to_vec();
        let gripper = gripper_blind_to.and_then(|blind| Some((all.pop()?, blind)));
        Ok(Self {
            motion: Ensemble::new(all),
            gripper,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gripper_entry_comes_from_the_gripper_network_blind_to_its_input_and_the_file_round_trips()
     {
        let (inputs, hidden) = (4, [8]);
        let motion = Ensemble::new(vec![
            Mlp::new(inputs, &hidden, Action::LEN, 0),
            Mlp::new(inputs, &hidden, Action::LEN, 1),
        ]);
        let gripper = Mlp::new(inputs, &hidden, Action::LEN, 2);
        let networks = Networks::new(motion.clone(), Some((gripper.clone(), 3)));
        let x = [0.3, -1.0, 0.5, 2.0];
        let row = networks.forward_one(&x);
        let mean = motion.forward_one(&x);
        for i in (0..Action::LEN).filter(|&i| i != Action::GRIPPER) {
            assert!((row[i] - mean[i]).abs() < 1e-6, "entry {i}");
        }
        let blind = gripper.forward_one(&[0.3, -1.0, 0.5, 0.0])[Action::GRIPPER];
        assert!((row[Action::GRIPPER] - blind).abs() < 1e-6);
        assert!(
            (mean[Action::GRIPPER] - blind).abs() > 1e-6,
            "not the motion's"
        );
        // Whatever the gripper's opening reads, the gripper's entry does not move.
        let opened = networks.forward_one(&[0.3, -1.0, 0.5, -3.0]);
        assert!((opened[Action::GRIPPER] - blind).abs() < 1e-6);

        let bytes = networks.to_bytes().expect("bytes");
        let read = Networks::from_bytes(&bytes, 2, Some(3), inputs, &hidden, Action::LEN)
            .expect("it reads back");
        assert_eq!(read.forward_one(&x), row);
        assert!(matches!(
            Networks::from_bytes(&bytes, 0, Some(3), inputs, &hidden, Action::LEN),
            Err(MlpError::NoMembers)
        ));
        // Read as three motion networks, the file holds too few.
        assert!(Networks::from_bytes(&bytes, 3, Some(3), inputs, &hidden, Action::LEN).is_err());
    }
}
