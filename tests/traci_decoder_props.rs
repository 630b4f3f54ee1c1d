//! Property tests: no input makes the decoders panic.

use mpcformer::traci::codec::{Reader, Value, Writer};
use mpcformer::traci::message::{put_command, read_command, read_status};
use proptest::prelude::*;

fn arb_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        any::<u8>().prop_map(Value::UByte),
        any::<i8>().prop_map(Value::Byte),
        any::<i32>().prop_map(Value::Int),
        any::<f64>().prop_filter("NaN breaks equality", |x| !x.is_nan()).prop_map(Value::Double),
        ".{0,12}".prop_map(Value::String),
        prop::collection::vec(".{0,5}", 0..4).prop_map(Value::StringList),
        (-1e6f64..1e6, -1e6f64..1e6).prop_map(|(x, y)| Value::Position2D(x, y)),
        any::<[u8; 4]>().prop_map(Value::Color),
    ];
    leaf.prop_recursive(3, 16, 4, |inner| prop::collection::vec(inner, 0..4).prop_map(Value::Compound))
}

fn decode_everything(bytes: &[u8]) {
    let _ = Reader::new(bytes).value();
    let mut r = Reader::new(bytes);
    while let Ok((_, mut c)) = read_command(&mut r) {
        let _ = c.value();
    }
    let _ = read_status(&mut Reader::new(bytes));
}

proptest! {
    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        decode_everything(&bytes);
    }

    #[test]
    fn valid_values_round_trip(v in arb_value()) {
        let mut w = Writer::new();
        w.value(&v);
        let bytes = w.into_bytes();
        let mut r = Reader::new(&bytes);
        prop_assert_eq!(r.value().unwrap(), v);
        prop_assert!(r.finish("value").is_ok());
    }

    #[test]
    fn mutated_messages_never_panic(v in arb_value(), flips in prop::collection::vec((any::<usize>(), any::<u8>()), 1..6), cut in any::<usize>()) {
        let mut w = Writer::new();
        w.value(&v);
        let mut cmd = Vec::new();
        put_command(&mut cmd, 0xB4, w.as_bytes());
        for (at, byte) in flips {
            let i = at % cmd.len();
            cmd[i] = byte;
        }
        let cut = cut % (cmd.len() + 1);
        decode_everything(&cmd[..cut]);
        decode_everything(&cmd);
    }
}
