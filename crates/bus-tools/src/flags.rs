//! Names of the bits of a flags member, from the `FLAG_*` constants of the `.lcm` sources: a
//! member called `flags` (or `..._flags`) takes the constants of its own struct, unless its
//! comment names another struct's (`(arm_status_t.FLAG_*)`), as `ee_arm_state_t.arm_flags`
//! and `resolution_arm_t.flags` do. No per-type code: a new flag in a `.lcm` file is named
//! everywhere at once.

use lcmgen::{ConstValue, Member, Struct, TypeName};

use crate::dynamic::Types;

/// Whether a member holds flag bits.
pub fn is_flags(member: &Member) -> bool {
    member.dims.is_empty() && (member.name == "flags" || member.name.ends_with("_flags"))
}

/// The (bit, name) pairs of a flags member (`FLAG_SAFE_ZERO = 1` gives `(1, "SAFE_ZERO")`),
/// `None` for a member that holds no flags or whose constants are not found.
pub fn flag_bits(types: &Types, owner: &Struct, member: &Member) -> Option<Vec<(i64, String)>> {
    if !is_flags(member) {
        return None;
    }
    // `<type>.FLAG_` in the member's comment names the struct that defines the bits.
    let named = member.doc.iter().find_map(|line| {
        let at = line.find(".FLAG_")?;
        let start = line[..at]
            .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .map_or(0, |i| i + 1);
        Some(line[start..at].to_string())
    });
    let source = match named {
        Some(short) => {
            let package = owner.name.package.clone();
            let name = TypeName {
                package,
                name: short,
            };
            &types.schema().structs()[types.schema().index_of(&name)?]
        }
        None => owner,
    };
    let bits: Vec<(i64, String)> = source
        .constants
        .iter()
        .filter_map(|c| {
            let name = c.name.strip_prefix("FLAG_")?;
            match c.value {
                ConstValue::Int(v) => Some((v, name.to_string())),
                ConstValue::Float(_) => None,
            }
        })
        .collect();
    (!bits.is_empty()).then_some(bits)
}

/// The names of the set bits, `|`-joined in bit order; a bit without a constant as `BIT<k>`.
pub fn flag_names(value: i64, bits: &[(i64, String)]) -> String {
    let mut names = Vec::new();
    for k in 0..64 {
        let bit = 1i64 << k;
        if value & bit == 0 {
            continue;
        }
        match bits.iter().find(|(b, _)| *b == bit) {
            Some((_, name)) => names.push(name.clone()),
            None => names.push(format!("BIT{k}")),
        }
    }
    names.join("|")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn member_of<'a>(types: &'a Types, ty: &str, member: &str) -> (&'a Struct, &'a Member) {
        let i = types.schema().index_of(&TypeName::parse(ty)).unwrap();
        let s = &types.schema().structs()[i];
        (s, s.member(member).unwrap())
    }

    #[test]
    fn flags_take_their_own_struct_or_the_one_their_comment_names() {
        let types = Types::stack().unwrap();
        let (s, m) = member_of(types, "dualarm.planner_status_t", "flags");
        let bits = flag_bits(types, s, m).unwrap();
        assert_eq!(bits[0], (1, "BOUND_LEFT".to_string()));
        assert_eq!(flag_names(2 | 32, &bits), "COLLISION|GOAL_REACHED");
        let (s, m) = member_of(types, "dualarm.ee_arm_state_t", "arm_flags");
        let bits = flag_bits(types, s, m).unwrap();
        assert_eq!(flag_names(16, &bits), "FAULT", "arm_status_t's bits");
        let (s, m) = member_of(types, "dualarm.resolution_arm_t", "flags");
        let bits = flag_bits(types, s, m).unwrap();
        assert_eq!(
            flag_names(8, &bits),
            "NO_STATE",
            "resolution_status_t's bits"
        );
        let (s, m) = member_of(types, "dualarm.arm_status_t", "limited_joints");
        assert!(flag_bits(types, s, m).is_none());
    }

    #[test]
    fn unknown_bits_are_numbered_and_no_bits_is_empty() {
        let bits = vec![(1, "A".to_string()), (4, "C".to_string())];
        assert_eq!(flag_names(0, &bits), "");
        assert_eq!(flag_names(1 | 2 | 4, &bits), "A|BIT1|C");
        assert_eq!(flag_names(-1, &bits).split('|').count(), 64);
    }
}
