//! A command that takes its own arguments or one of its subcommands (`vtrn montecarlo
//! SCENARIO …` or `vtrn montecarlo merge …`), parsed by hand: clap's derive cannot make
//! a flattened argument group optional when the group flattens arguments of its own
//! (the backend flags), so the derive's `Option<Args>` would never be filled.

use clap::{ArgMatches, Args, Command, FromArgMatches, Subcommand};

/// Either the subcommand `C` (when one is named) or the command's own arguments `A`.
#[derive(Debug)]
pub enum OrSubcommand<A, C> {
    Run(A),
    Sub(C),
}

impl<A: FromArgMatches, C: FromArgMatches> FromArgMatches for OrSubcommand<A, C> {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        Ok(match m.subcommand_name() {
            Some(_) => OrSubcommand::Sub(C::from_arg_matches(m)?),
            None => OrSubcommand::Run(A::from_arg_matches(m)?),
        })
    }
    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

impl<A: Args, C: Subcommand> Args for OrSubcommand<A, C> {
    fn augment_args(cmd: Command) -> Command {
        C::augment_subcommands(A::augment_args(cmd))
            .args_conflicts_with_subcommands(true)
            .subcommand_negates_reqs(true)
    }
    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}
