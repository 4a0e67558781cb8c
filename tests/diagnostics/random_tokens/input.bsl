? if ; if = ) else { for ? : ? radiance color radiance , ]] 1.0 ( radiance * #define if } : = if else : else ) if 1.0 u shader if , u u ; if ? } if } ]] = ; ( [[ { radiance shader u u radiance color 1.0 , ]] float color ? #define { : 
 { ; color , color #define ]] ]] + for radiance ) ? : if } + ) = float ; ( #define float } { ? * ? , ? u 
 else 
 : color if = : [[ ) color if return ]] : } if , 1.0 return u
